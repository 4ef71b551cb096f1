"""Faults for the sweep tests, as effect plugins (``--plugin tests/plugins/faults.py``).

``Detonator``: an external push of ``push`` epsilon/sigma per bead along +z that grows
exponentially with height - a run with it blows up (NaN) within a few hundred steps.
``WorkerKiller``: kills the process that builds it (``os._exit``) while the file named by the
environment variable RICEOMM_TEST_KILL_ONCE does not exist, creating the file first - so the
first worker to run it dies and the retried run succeeds. Neither is physics.
"""

import os
from pathlib import Path

import openmm

from riceomm.effects import Effect, Parameter


class Detonator(Effect):
    parameters = {"push": Parameter(1e3, "epsilon/sigma", "push per bead at z = 0", low=0.0)}
    prefix = "boom"
    stress_role = "none"
    physics = "test fault: forces that blow a run up"

    def add_to(self, system, assembly):
        f = self._own(openmm.CustomExternalForce(f"-{self.strength_name}*{self['push']}*exp(z)"))
        for i in range(system.getNumParticles()):
            f.addParticle(i, [])
        system.addForce(f)
        self._forces = [f]


class WorkerKiller(Effect):
    parameters = {"unused": Parameter(0.0, "1", "no meaning", low=0.0)}
    prefix = "killer"
    stress_role = "none"
    physics = "test fault: the first process that builds it dies"

    def add_to(self, system, assembly):
        marker = os.environ.get("RICEOMM_TEST_KILL_ONCE")
        if marker and not Path(marker).exists():
            Path(marker).write_text(str(os.getpid()))
            os._exit(17)
        f = self._own(openmm.CustomExternalForce(f"0*{self.strength_name}*x"))
        system.addForce(f)
        self._forces = [f]
