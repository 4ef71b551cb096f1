"""Bad input ends with a clear message naming the parameter and value; no traceback from the CLI."""

from __future__ import annotations

import numpy as np
import pytest

from riceomm.cli import main
from riceomm.engine import EngineSettings, SimulationBlewUpError
from riceomm.model.assembly import BoxTooSmallError, check_box
from riceomm.protocols.compression import CompressionSpec, FrameReporter


def run_cli(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("argv, needle", [
    (["protocol", "nosuchsim"], "protocol 'nosuchsim' not found"),
    (["protocol", "sim1", "--scale", "huge"], "scale='huge'"),
    (["protocol", "sim1", "--dt", "-0.001"], "dt=-0.001"),
    (["protocol", "sim1", "--temperature", "-1"], "temperature=-1"),
    (["protocol", "sim1", "--steps", "0"], "total_steps=0"),
    (["protocol", "sim1", "--only", "K=3"], "no sweep point"),
])
def test_cli_user_errors(capsys, argv, needle):
    code, out, err = run_cli(capsys, *argv)
    assert code == 2
    assert needle in err
    assert "Traceback" not in err


def test_cli_unknown_platform(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["protocol", "sim1", "--platform", "Quantum"])
    assert exc.value.code == 2
    assert "Quantum" in capsys.readouterr().err


def test_cli_help_and_list(capsys):
    with pytest.raises(SystemExit):
        main(["protocol", "--help"])
    text = capsys.readouterr().out
    for needle in ("[tau]", "--scale", "--platform", "--seed", "--steps", "--out"):
        assert needle in text
    code, out, _ = run_cli(capsys, "protocol", "--list")
    assert code == 0 and "sim1" in out and "sim4" in out and "paper27" in out


def test_parameter_errors_name_value():
    from riceomm.protocols.compression import RunConfig
    from riceomm.effects import Model
    with pytest.raises(ValueError, match="K=-5"):
        RunConfig(model=Model(K=-5))
    with pytest.raises(ValueError, match="epsilon=-1"):
        Model(epsilon=-1)
    with pytest.raises(ValueError, match="packing_epsilon|epsilon=-2"):
        RunConfig(packing_epsilon=-2)
    with pytest.raises(ValueError, match="compression_rate=0"):
        CompressionSpec(compression_rate=0)
    with pytest.raises(ValueError, match="poisson_ratio=0.7"):
        CompressionSpec(poisson_ratio=0.7)


def test_box_below_twice_cutoff():
    check_box([5.0, 6.0, 7.0], 2.5)
    with pytest.raises(BoxTooSmallError, match=r"Lz=4\.9 sigma is below twice the cutoff"):
        check_box([6.0, 6.0, 4.9], 2.5)


def test_box_guard_during_compression(small_packing, tmp_path):
    """A fixed replicate_z=1 with a strain past the limit is refused before any step is run."""
    from riceomm.protocols.compression import RunConfig, run_compression
    from riceomm.model.grain import GrainSpec
    from riceomm.model.packing import PackingSpec
    cfg = RunConfig(grain=GrainSpec(n_beads=30), packing=PackingSpec(grid=(2, 2, 2), seed=3),
                    compression=CompressionSpec(compression_rate=1.0, total_steps=1000, max_strain=0.7,
                                                replicate_z=1),
                    engine=EngineSettings(platform="CPU"))
    asm, info = small_packing
    import io, json
    from riceomm.io import atomic_write_bytes
    cache = tmp_path / "cache"
    cache.mkdir()
    buf = io.BytesIO()
    np.savez(buf, positions=asm.positions, box=asm.box, info=json.dumps(info))
    atomic_write_bytes(cache / f"packing-{cfg.packing_key()}.npz", buf.getvalue())
    with pytest.raises(BoxTooSmallError, match="replicate_z=1"):
        run_compression(cfg, tmp_path / "run", packing_cache=cache, log=lambda *a: None, progress=False)


class _FakeState:
    def __init__(self, n, bad):
        import openmm.unit as u
        self.n, self.bad, self.u = n, bad, u

    def getPositions(self, asNumpy=True):
        return np.full((self.n, 3), np.nan if self.bad else 1.0) * self.u.nanometer

    def getVelocities(self, asNumpy=True):
        return np.zeros((self.n, 3)) * self.u.nanometer / self.u.picosecond

    def getPeriodicBoxVectors(self, asNumpy=True):
        return np.eye(3) * 10 * self.u.nanometer

    def getPotentialEnergy(self):
        return (float("nan") if self.bad else 0.0) * self.u.kilojoule_per_mole

    def getKineticEnergy(self):
        return 0.0 * self.u.kilojoule_per_mole


def test_nan_energy_is_a_clear_error():
    from riceomm.protocols.compression import RunConfig
    rep = FrameReporter.__new__(FrameReporter)
    rep.config = RunConfig(name="demo")
    with pytest.raises(SimulationBlewUpError, match=r"run 'demo' blew up at step 1234.*potential energy nan"):
        rep.write_frame(1234, _FakeState(4, bad=True))


@pytest.mark.parametrize("kw, match", [
    (dict(bonds="rigid"), r"bonds='rigid' must be one of 'harmonic', 'constraints'"),
    (dict(threads=0), r"threads=0 must be a positive integer"),
    (dict(threads=True), r"threads=True must be a positive integer"),
])
def test_engine_settings_name_the_bad_field_and_value(kw, match):
    with pytest.raises(ValueError, match=match):
        EngineSettings(**kw)
