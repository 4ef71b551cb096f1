"""Reference and CPU platforms agree on energies and forces of the same configuration."""

from __future__ import annotations

import numpy as np
import openmm
import pytest

from riceomm.effects import GrainHardness, LJAdhesion
from riceomm.model.assembly import build_system
from riceomm.kernels import plugin
from riceomm.platforms import PLATFORM_NAMES, choose_platform, get_platform, make_context

from conftest import PLATFORMS

plugin_only = pytest.mark.skipif(not plugin.available(), reason="riceomm's C++ kernels do not build here")


def _state(asm, platform):
    system = build_system(asm, [GrainHardness(K=100.0), LJAdhesion(epsilon=1.5)])
    ctx = make_context(system, openmm.VerletIntegrator(0.001), platform)
    ctx.setPositions(asm.positions)
    st = ctx.getState(getEnergy=True, getForces=True)
    return st.getPotentialEnergy()._value, st.getForces(asNumpy=True)._value


@pytest.mark.skipif("CPU" not in PLATFORMS, reason="CPU platform not in this OpenMM build")
def test_reference_and_cpu_agree(small_packing):
    asm, _ = small_packing
    e_ref, f_ref = _state(asm, "Reference")
    e_cpu, f_cpu = _state(asm, "CPU")
    # CPU computes forces in single precision (~1e-7 relative per term; sums of ~1e4 terms)
    assert e_cpu == pytest.approx(e_ref, rel=1e-5, abs=1e-4)
    scale = np.sqrt((f_ref**2).sum(axis=1).mean())
    assert np.abs(f_cpu - f_ref).max() < 1e-4 * max(scale, 1.0) * 10


def test_unknown_platform_is_named():
    with pytest.raises(ValueError, match="platform='Quantum'"):
        get_platform("Quantum")


# ---- "auto": Reference unless a force has a CPU kernel of its own or bonds are constraints -----------

def _system(asm, *extra, engine=None):
    from riceomm.effects import Model
    from riceomm.engine import EngineSettings
    eng = engine or EngineSettings()
    return build_system(asm, Model(K=100.0, epsilon=1.0, effects=extra).effects(), bonds=eng.bonds,
                        bond_k=eng.bond_k, lj=eng.lj_kernel(), bonded=eng.bonded_kernel())


@plugin_only
def test_auto_picks_reference_unless_a_force_has_a_cpu_kernel_or_bonds_are_constrained(small_packing):
    from riceomm.effects import CapillaryBridge, LoadHistoryAdhesion, MoistureHardness, PlasticCreep, SoftSurfaceLayer
    from riceomm.engine import EngineSettings
    asm, _ = small_packing
    assert choose_platform("auto", _system(asm)) == "Reference"
    assert choose_platform("auto", _system(asm, MoistureHardness(strength=0.5))) == "Reference"  # its C++ angles
    assert choose_platform("auto", _system(asm, CapillaryBridge(strength=1.0))) == "Reference"  # its C++ pair kind
    assert choose_platform("auto", _system(asm, LoadHistoryAdhesion(strength=1.0))) == "Reference"
    assert choose_platform("auto", _system(asm, SoftSurfaceLayer(strength=1.0))) == "Reference"  # its C++ pair kind
    assert choose_platform("auto", _system(asm, SoftSurfaceLayer(strength=1.0),
                                           engine=EngineSettings(lj="custom"))) == "CPU"  # a CustomNonbondedForce
    assert choose_platform("auto", _system(asm, PlasticCreep(strength=1.0))) == "Reference"  # its C++ angles
    with_plate = _system(asm)
    with_plate.addForce(openmm.CustomExternalForce("z^2"))  # a test's apparatus
    assert choose_platform("auto", with_plate) == "Reference"
    assert choose_platform("auto", _system(asm, engine=EngineSettings(lj="custom"))) == "CPU"
    assert choose_platform("auto", _system(asm, engine=EngineSettings(bonds="constraints"))) == "CPU"
    assert choose_platform("auto", openmm.System()) == "CPU"  # nothing to judge by
    assert choose_platform("auto") == "CPU"
    for name in PLATFORM_NAMES:  # a named platform is kept whatever the forces
        assert choose_platform(name, _system(asm)) == name


def test_auto_is_the_default_and_named_in_errors():
    from riceomm.engine import EngineSettings
    assert EngineSettings().platform == "auto"
    assert "platform" not in EngineSettings().physics_dict()  # where a run goes does not key its result
    with pytest.raises(ValueError, match="platform='Quantum' is unknown; choose one of auto, Reference"):
        EngineSettings(platform="Quantum")


@plugin_only
@pytest.mark.skipif("CPU" not in PLATFORMS, reason="CPU platform not in this OpenMM build")
def test_an_auto_run_is_the_cpu_run_bit_for_bit_and_records_where_it_ran(tmp_path):
    """The default model on "auto" runs on Reference; every frame equals the CPU platform's, the run's
    files say which platform ran it, and a checkpoint written on CPU resumes there."""
    import json
    import pandas as pd
    from dataclasses import replace
    from riceomm.protocols import compression as C
    from test_run import small_config
    frames = {}
    for name in ("auto", "CPU"):
        cfg = small_config(platform=name)
        frames[name] = C.run_compression(cfg, tmp_path / name, packing_cache=tmp_path / "packings",
                                         log=lambda *a: None, progress=False)
    pd.testing.assert_frame_equal(frames["auto"], frames["CPU"], check_exact=True)
    assert json.loads((tmp_path / "auto" / "run.json").read_text())["platform"] == "Reference"
    assert json.loads((tmp_path / "CPU" / "run.json").read_text())["platform"] == "CPU"
    assert json.loads((tmp_path / "auto" / "checkpoint.json").read_text())["platform"] == "Reference"
    # an unfinished run checkpointed on CPU, resumed under "auto": it goes on on CPU (the checkpoint
    # loads on the platform that wrote it only), the same frames
    run = tmp_path / "CPU"
    info = json.loads((run / "run.json").read_text())
    info["status"] = "running"
    (run / "run.json").write_text(json.dumps(info))
    log = []
    again = C.run_compression(small_config(platform="auto"), run, packing_cache=tmp_path / "packings",
                              log=log.append, progress=False)
    assert any("resuming at step" in m for m in log) and not any("does not load" in m for m in log), log
    pd.testing.assert_frame_equal(again, frames["CPU"], check_exact=True)
    assert json.loads((run / "run.json").read_text())["platform"] == "CPU"


@plugin_only
@pytest.mark.skipif("CPU" not in PLATFORMS, reason="CPU platform not in this OpenMM build")
@pytest.mark.parametrize("effect", ["SoftSurfaceLayer", "LoadHistoryAdhesion"])
def test_an_effect_on_openmm_custom_forces_gives_one_run_at_any_cpu_thread_count(small_packing, effect):
    """OpenMM's CPU kernels sum per thread; beside riceomm's kernels they run on one thread, so a model
    with an effect on OpenMM's custom forces (``lj="custom"``: the effect's CustomNonbondedForce, not
    its C++ pair kind) gives the same run at 1, 2 and 3 threads (before: 1e-9 sigma apart after 500
    steps on 1000 beads, then chaos)."""
    from conftest import final_positions
    from riceomm.effects import Model
    from riceomm.engine import EngineSettings
    asm = small_packing[0].replicated(2, 2, 1)  # 960 beads: several of OpenMM's thread blocks
    runs = [final_positions(asm, Model(K=100.0, epsilon=1.0, effects=[{"type": effect, "strength": 1.0}]).effects(),
                            EngineSettings(platform="CPU", threads=t, lj="custom"), 5, 400) for t in (1, 2, 3)]
    assert np.array_equal(runs[0], runs[1]) and np.array_equal(runs[0], runs[2])


@plugin_only
def test_a_checkpoint_naming_an_unknown_platform_is_moved_aside_not_loaded(tmp_path):
    """checkpoint.json's platform is where the checkpoint loads: an unknown one is reported with the
    file, field and value, the files moved aside, the run made again (the same frames)."""
    import json
    import pandas as pd
    from riceomm.protocols import compression as C
    from test_run import small_config
    run, cache = tmp_path / "run", tmp_path / "packings"
    done = C.run_compression(small_config(platform="auto"), run, packing_cache=cache, log=lambda *a: None, progress=False)
    info = json.loads((run / "run.json").read_text())
    (run / "run.json").write_text(json.dumps({**info, "status": "running"}))
    meta = json.loads((run / "checkpoint.json").read_text())
    (run / "checkpoint.json").write_text(json.dumps({**meta, "platform": "Quantum"}))
    log = []
    again = C.run_compression(small_config(platform="auto"), run, packing_cache=cache, log=log.append, progress=False)
    assert any("checkpoint.json field platform='Quantum' is not a platform of this machine" in m for m in log), log
    assert list(run.glob("damaged-*"))
    pd.testing.assert_frame_equal(again, done, check_exact=True)


@plugin_only
@pytest.mark.skipif("CPU" not in PLATFORMS, reason="CPU platform not in this OpenMM build")
def test_a_test_with_apparatus_and_an_angle_effect_runs_on_reference_as_on_cpu_bit_for_bit(tmp_path):
    """The pull-off test (three CustomExternalForces) with PlasticCreep (riceomm's angle kernel and its
    updater): "auto" runs it on Reference, every observable the CPU platform's to the last bit."""
    from riceomm import platforms
    from riceomm.effects import Model
    from riceomm.engine import EngineSettings
    from riceomm.virtual.adhesion import adhesion_test
    model = Model().with_effects({"type": "PlasticCreep", "strength": 1.0})
    params = {"n_beads": 30, "preload": 20.0, "hold_time": 0.2, "relax_time": 0.2, "max_pull_distance": 0.5,
              "seed": 4}
    rows = {}
    for name in ("auto", "CPU"):
        n = len(platforms.CHOSEN)
        rows[name] = adhesion_test(params, tmp_path / name, EngineSettings(platform=name, threads=1), log=lambda *a: None,
                                   model=model)
        assert platforms.CHOSEN[n:][-1] == ("Reference" if name == "auto" else "CPU")
    assert rows["auto"] == rows["CPU"]
    assert rows["auto"][3]["value"] > 0  # the preload was reached: the run did something
