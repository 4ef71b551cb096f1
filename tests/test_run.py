"""A whole compression run on a small system: files, re-analysis through mdtraj, checkpoint/resume."""

from __future__ import annotations

import json
import shutil

import mdtraj as md
import numpy as np
import openmm
import pandas as pd
import pytest

from riceomm.protocols.trajectory import recompute_frames
from riceomm.engine import EngineSettings
from riceomm.model.grain import GrainSpec
from riceomm.effects import Model
from riceomm.model.packing import PackingSpec
from riceomm.protocols import compression as C

from conftest import PLATFORMS


def small_config(name="small", platform="Reference", bonds="harmonic", **comp):
    kw = dict(compression_rate=0.5, total_steps=400, output_interval=100, max_strain=0.5, relax_time=0.1)
    kw.update(comp)
    return C.RunConfig(name=name, model=Model(K=100.0, epsilon=1.0), seed=3, grain=GrainSpec(n_beads=30),
                       packing=PackingSpec(grid=(2, 2, 2), free_volume=0.30, seed=3, compress_time=1.0,
                                           relax_time=0.5),
                       compression=C.CompressionSpec(**kw), engine=EngineSettings(platform=platform, bonds=bonds))


@pytest.fixture(scope="session")
def cache(tmp_path_factory):
    """Packing cache; the packing (platform-independent key) is built on CPU for speed."""
    path = tmp_path_factory.mktemp("packings")
    C.get_packing(small_config(platform="CPU" if "CPU" in PLATFORMS else "Reference"), path, log=lambda *a: None)
    return path


@pytest.fixture(scope="session")
def finished_run(tmp_path_factory, cache):
    out = tmp_path_factory.mktemp("run")
    df = C.run_compression(small_config(), out, packing_cache=cache, log=lambda *a: None, progress=False)
    return out, df


def test_outputs(finished_run):
    out, df = finished_run
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "done"
    assert set(C.COLUMNS) == set(df.columns)
    assert all("[" in c for c in df.columns if c.startswith("stress"))  # units in the names
    assert df["step"].tolist() == [0, 100, 200, 300, 400]
    # engineering strain follows the true-strain schedule 1 - exp(-rate t); the box is piecewise
    # constant between rescales, so a frame sees the box set one rescale interval (10 steps) earlier
    lag = np.where(df["step"] > 0, 10 * 0.001, 0.0)
    np.testing.assert_allclose(df["strain"], 1 - np.exp(-0.5 * (df["time [tau]"] - lag)), atol=1e-6)
    # lateral box grows with Poisson ratio 0.2 in true strain
    np.testing.assert_allclose(np.log(df["box_x [sigma]"] / df["box_x [sigma]"][0]),
                               0.2 * df["true_strain"], atol=1e-5)
    assert (df["stress_zz [epsilon/sigma^3]"] - df["stress_zz_virial [epsilon/sigma^3]"]).abs().max() > 0
    # the System round-trips through XML
    system = openmm.XmlSerializer.deserialize((out / "system.xml").read_text())
    assert system.getNumParticles() == info["n_grains"] * 30
    names = [f.getName() for f in system.getForces()]
    if "StiffBonds" in names:  # native bonded kernel
        bonds = system.getForce(names.index("StiffBonds"))
        assert bonds.getNumBonds() == info["n_grains"] * 44  # the 30-bead grain has 44 bonds
    else:  # the C++ GrainBondedForce holds the bonds: molecules are the grains
        assert "GrainBonded" in names
        ctx = openmm.Context(system, openmm.VerletIntegrator(0.001), openmm.Platform.getPlatformByName("Reference"))
        assert len(ctx.getMolecules()) == info["n_grains"]
        assert all(len(m) == 30 for m in ctx.getMolecules())
    traj = md.load(str(out / "trajectory.h5"))
    assert traj.n_frames == len(df) and traj.n_residues == info["n_grains"]
    assert all(r.n_atoms == 30 for r in traj.topology.residues)
    np.testing.assert_allclose(traj.unitcell_lengths[:, 2], df["box_z [sigma]"], rtol=1e-6)


def test_recomputed_from_trajectory_equals_reported(finished_run):
    out, df = finished_run
    again = recompute_frames(out)
    for col in ("strain", "stress_zz [epsilon/sigma^3]", "stress_xx [epsilon/sigma^3]",
                "stress_zz_virial [epsilon/sigma^3]", "force_z [epsilon/sigma]", "coordination_number"):
        np.testing.assert_allclose(again[col], df[col], rtol=1e-9, atol=1e-9, err_msg=col)


def test_done_run_is_reused(finished_run, cache):
    out, df = finished_run
    again = C.run_compression(small_config(), out, packing_cache=cache, log=lambda *a: None, progress=False)
    pd.testing.assert_frame_equal(again, df)
    with pytest.raises(ValueError, match=r"holds a different run \(compression.compression_rate: 0.5 in run.json, "
                                         r"0.25 now\)"):
        C.run_compression(small_config(compression_rate=0.25), out, packing_cache=cache, log=lambda *a: None,
                          progress=False)


def interrupt_at_step_300(folder, cache, monkeypatch, log=lambda *a: None) -> None:
    """Run small_config() into ``folder`` and stop it (KeyboardInterrupt) as it writes step 300."""
    original = C.FrameReporter.write_frame

    def crash(self, step, state):
        if step == 300:
            raise KeyboardInterrupt
        return original(self, step, state)

    monkeypatch.setattr(C.FrameReporter, "write_frame", crash)
    with pytest.raises(KeyboardInterrupt):
        C.run_compression(small_config(), folder, packing_cache=cache, log=log, progress=False)
    monkeypatch.setattr(C.FrameReporter, "write_frame", original)


def test_interrupted_run_resumes_where_it_stopped(tmp_path, cache, finished_run, monkeypatch):
    _, reference = finished_run
    interrupt_at_step_300(tmp_path, cache, monkeypatch)
    part = pd.read_csv(tmp_path / "frames.csv")
    assert part["step"].tolist() == [0, 100, 200]  # what was computed is kept
    done = C.run_compression(small_config(), tmp_path, packing_cache=cache, log=lambda *a: None, progress=False)
    assert done["step"].tolist() == [0, 100, 200, 300, 400]
    assert md.load(str(tmp_path / "trajectory.h5")).n_frames == 5
    assert not (tmp_path / "trajectory.frames").exists()  # the raw frames go once the run is done
    # the checkpoint carries positions, velocities and the RNG: the resumed run is the same run
    np.testing.assert_allclose(done["stress_zz [epsilon/sigma^3]"], reference["stress_zz [epsilon/sigma^3]"],
                               rtol=1e-6, atol=1e-8)


def test_replication_reaches_the_strain(finished_run):
    out, _ = finished_run
    info = json.loads((out / "run.json").read_text())
    assert info["replicate_z"] == C.replication_needed(info["box0 [sigma]"][2] / info["replicate_z"], 2.5,
                                                       info["final_strain"])
    assert info["strain_limit_2cutoff"] >= info["final_strain"]
    assert C.replication_needed(15.0, 2.5, 0.8) == 2 and C.replication_needed(15.0, 2.5, 0.6) == 1


def test_constrained_reference_holds_bond_lengths(tmp_path, cache):
    """The design card's representation: bonds as OpenMM constraints, lengths held to the tolerance."""
    cfg = small_config(bonds="constraints", total_steps=200)
    C.run_compression(cfg, tmp_path, packing_cache=cache, log=lambda *a: None, progress=False)
    system = openmm.XmlSerializer.deserialize((tmp_path / "system.xml").read_text())
    assert system.getNumConstraints() == system.getNumParticles() // 30 * 44
    traj = md.load(str(tmp_path / "trajectory.h5"))
    b = np.array([[a.index, c.index] for a, c in traj.topology.bonds])
    d = md.compute_distances(traj, b, periodic=False)
    assert np.abs(d - 1.0).max() < 1e-5  # float32 storage ~1e-6; tolerance 1e-6 relative in the solver


def test_stacked_copies_are_an_exact_periodic_image(cache):
    """Two copies of a periodic packing stacked along z: twice the energy, the same grain stress."""
    from riceomm.analysis.stress import grain_stress
    from riceomm.engine import make_simulation, read_state

    cfg = small_config()
    single, _ = C.get_packing(cfg, cache, log=lambda *a: None)
    states = []
    for copies in (1, 2):
        asm = single.replicated(1, 1, copies)
        sim = make_simulation(asm, cfg.effects(), cfg.engine, seed=1)
        states.append(read_state(sim.context, energy=True))
    one, two = states
    np.testing.assert_allclose(two["potential"], 2 * one["potential"], rtol=1e-9)
    pair = cfg.effects()
    s1 = grain_stress(one["positions"], one["box"], 30, pair, single.excluded_pairs()).configurational
    stacked = C.stack_z(one["positions"], one["box"][2], 2)
    s2 = grain_stress(stacked, one["box"] * [1, 1, 2], 30, pair,
                      single.replicated(1, 1, 2).excluded_pairs()).configurational
    np.testing.assert_allclose(s2, s1, rtol=1e-9, atol=1e-12)


def crash_twice_and_resume(cfg, out, cache, monkeypatch, crash_steps):
    """Interrupt ``cfg``'s run in ``out`` at each of ``crash_steps`` (frames), then let it finish."""
    original = C.FrameReporter.write_frame
    for crash_at in crash_steps:
        def crash(self, step, state, crash_at=crash_at):
            if step == crash_at:
                raise KeyboardInterrupt
            return original(self, step, state)

        monkeypatch.setattr(C.FrameReporter, "write_frame", crash)
        with pytest.raises(KeyboardInterrupt):
            C.run_compression(cfg, out, packing_cache=cache, log=lambda *a: None, progress=False)
    monkeypatch.setattr(C.FrameReporter, "write_frame", original)
    return C.run_compression(cfg, out, packing_cache=cache, log=lambda *a: None, progress=False)


def test_copies_are_stacked_when_needed_and_resume_across_it(tmp_path, cache, monkeypatch):
    """replicate_when='needed': one packing while its box allows, then two exact images; resumable."""
    kw = dict(compression_rate=1.0, total_steps=600, max_strain=0.45, replicate_when="needed")
    cfg = small_config(**kw)
    ref = C.run_compression(cfg, tmp_path / "a", packing_cache=cache, log=lambda *a: None, progress=False)
    info = json.loads((tmp_path / "a" / "run.json").read_text())
    lz1 = info["box0 [sigma]"][2] / 2
    assert info["replicate_z"] == 2 and info["n_grains"] == 16
    # stacked at the last frame where the single box is still >= 2 cutoff
    k = info["replicated_at_step"]
    assert lz1 * np.exp(-1.0 * k * 0.001) >= 5.0 > lz1 * np.exp(-1.0 * (k + 100) * 0.001)
    traj = md.load(str(tmp_path / "a" / "trajectory.h5"))
    n = traj.n_atoms // 2
    gap = np.abs(traj.xyz[:, n:] - traj.xyz[:, :n] - np.c_[0 * traj.unitcell_lengths[:, :2],
                                                             traj.unitcell_lengths[:, 2:] / 2][:, None]).max(axis=(1, 2))
    steps = ref["step"].to_numpy()
    assert gap[steps <= k].max() < 1e-5  # frames before stacking are exact images
    assert gap[steps > k].min() > 1e-4    # after it the copies evolve on their own
    assert (np.diff(ref["box_z [sigma]"]) < 0).all()

    done = crash_twice_and_resume(cfg, tmp_path / "b", cache, monkeypatch, (k, k + 200))  # before, after stacking
    assert done["step"].tolist() == ref["step"].tolist()
    np.testing.assert_allclose(done["stress_zz [epsilon/sigma^3]"], ref["stress_zz [epsilon/sigma^3]"],
                               rtol=1e-6, atol=1e-8)


def test_one_packing_to_the_end_with_image_shifts_by_default(tmp_path, cache, monkeypatch):
    """replicate_when='auto' with riceomm's pair kernel: the single packing is simulated to the end,
    its box below twice the cutoff; every frame is the two stacked copies, exact images, so the
    analysis sees a box of twice the cutoff. Up to the frame where 'needed' stacks, the same run;
    resumable after the box went below twice the cutoff."""
    kw = dict(compression_rate=1.0, total_steps=600, max_strain=0.45)
    log = lambda *a: None
    ref = C.run_compression(small_config(**kw), tmp_path / "a", packing_cache=cache, log=log, progress=False)
    info = json.loads((tmp_path / "a" / "run.json").read_text())
    assert info["replicate_z"] == 2 and info["n_grains"] == 16 and info["simulated_grains"] == 8
    assert info["replicated_at_step"] is None
    assert ref["box_z [sigma]"].iloc[-1] / 2 < 5.0  # the simulated box ended below 2 x cutoff
    traj = md.load(str(tmp_path / "a" / "trajectory.h5"))
    n = traj.n_atoms // 2
    gap = np.abs(traj.xyz[:, n:] - traj.xyz[:, :n] - np.c_[0 * traj.unitcell_lengths[:, :2],
                                                             traj.unitcell_lengths[:, 2:] / 2][:, None]).max()
    assert gap < 1e-5  # every frame: exact images
    stacked = C.run_compression(small_config(**kw, replicate_when="needed"), tmp_path / "s", packing_cache=cache,
                                log=log, progress=False)
    k = json.loads((tmp_path / "s" / "run.json").read_text())["replicated_at_step"]
    col = "stress_zz [epsilon/sigma^3]"
    before = ref["step"] <= k
    np.testing.assert_allclose(ref.loc[before, col], stacked.loc[before, col], rtol=1e-6, atol=1e-8)
    assert not np.allclose(ref.loc[~before, col], stacked.loc[~before, col], rtol=1e-6)  # 8 vs 16 grains after
    done = crash_twice_and_resume(small_config(**kw), tmp_path / "b", cache, monkeypatch, (k + 100, k + 200))
    assert done["step"].tolist() == ref["step"].tolist()
    np.testing.assert_allclose(done[col], ref[col], rtol=1e-6, atol=1e-8)


def test_an_effect_on_an_openmm_periodic_force_falls_back_to_stacking(tmp_path, cache, monkeypatch):
    """OpenMM's periodic forces need a box of twice their cutoff: with such an effect 'auto' stacks
    the copies when needed (and says so in run.json after a resume past it), and 'never' is refused
    with the reason. CapillaryBridge and SoftSurfaceLayer, with the same cut-off in riceomm's pair
    kernel (image shifts), need no stacking."""
    kw = dict(compression_rate=1.0, total_steps=600, max_strain=0.45)
    # a CustomNonbondedForce of cut-off 1.62 sigma, as CapillaryBridge's (SoftSurfaceLayer of that
    # range, which this test used, is in the pair kernel since 2026-12-22)
    effect = {"type": "SoftRepulsion", "A": 2.0, "cutoff": 1.62}
    cfg = C.RunConfig(**{**small_config(**kw).__dict__, "model": Model(effects=[effect])})
    C.run_compression(cfg, tmp_path / "a", packing_cache=cache, log=lambda *a: None, progress=False)
    info = json.loads((tmp_path / "a" / "run.json").read_text())
    k = info["replicated_at_step"]
    assert k > 0 and info["simulated_grains"] == 16
    for kernel_effect in ({"type": "CapillaryBridge"}, {"type": "SoftSurfaceLayer", "thickness": 0.25}):
        in_kernel = C.RunConfig(**{**small_config(**kw).__dict__, "model": Model(effects=[kernel_effect])})
        C.run_compression(in_kernel, tmp_path / "d", packing_cache=cache, log=lambda *a: None, progress=False)
        info = json.loads((tmp_path / "d" / "run.json").read_text())
        assert info["replicated_at_step"] is None and info["simulated_grains"] == 8, kernel_effect
        shutil.rmtree(tmp_path / "d")
    crash_twice_and_resume(cfg, tmp_path / "c", cache, monkeypatch, (k + 100,))
    resumed = json.loads((tmp_path / "c" / "run.json").read_text())
    assert resumed["replicated_at_step"] == k and resumed["simulated_grains"] == 16
    never = C.RunConfig(**{**small_config(**kw, replicate_when="never").__dict__, "model": Model(effects=[effect])})
    with pytest.raises(C.BoxTooSmallError, match="replicate_when='never': a periodic force"):
        C.run_compression(never, tmp_path / "b", packing_cache=cache, log=lambda *a: None, progress=False)
    with pytest.raises(ValueError, match="replicate_when='later' must be one of auto, never, needed, start"):
        C.CompressionSpec(replicate_when="later")


@pytest.mark.parametrize("effect", [{"type": "LoadHistoryAdhesion", "interval": 20},
                                    {"type": "PlasticCreep", "interval": 20, "tau_p": 0.5},
                                    {"type": "ContactDamping"}])
def test_effect_history_survives_stacking_and_resume(tmp_path, cache, monkeypatch, effect):
    """A stateful effect's state (per bead, per angle, held forces) is checkpointed, tiled when the
    copies are stacked and restored on resume: the resumed run is the same run."""
    cfg = small_config(compression_rate=1.0, total_steps=600, max_strain=0.45, replicate_when="needed")
    cfg = C.RunConfig(**{**cfg.__dict__, "model": Model(effects=[effect])})
    ref = C.run_compression(cfg, tmp_path / "a", packing_cache=cache, log=lambda *a: None, progress=False)
    state = np.load(tmp_path / "a" / C.EFFECT_STATE)
    assert any(np.abs(v).max() > 0 for v in state.values())  # the history really built up
    k = json.loads((tmp_path / "a" / "run.json").read_text())["replicated_at_step"]
    done = crash_twice_and_resume(cfg, tmp_path / "b", cache, monkeypatch, (k, k + 200))  # before, after stacking
    np.testing.assert_allclose(done["stress_zz [epsilon/sigma^3]"], ref["stress_zz [epsilon/sigma^3]"],
                               rtol=1e-6, atol=1e-8)
    (tmp_path / "b" / C.EFFECT_STATE).write_bytes(b"garbage")
    (tmp_path / "b" / "run.json").write_text((tmp_path / "b" / "run.json").read_text().replace('"done"', '"running"'))
    with pytest.raises(ValueError, match="effect_state.npz is unreadable"):
        C.run_compression(cfg, tmp_path / "b", packing_cache=cache, log=lambda *a: None, progress=False)


def test_an_extra_pair_term_acts_in_the_run_and_its_stress(tmp_path, cache):
    """A compression run with a second LJ term (epsilon 1, force group 10) is the run at epsilon 2: LJ
    is linear in epsilon, so dynamics and reported stress agree. Not to rounding: the minimiser before
    the run follows forces summed in another order (C++ pair kernel + custom force vs one kernel) and
    lands 3e-4 apart; the base model's run (epsilon 1) is 100 times further."""
    cfg = small_config()
    two = C.RunConfig(**{**cfg.__dict__, "model": Model(epsilon=1.0, effects=[{"type": "LJAdhesion", "epsilon": 1.0}])})
    one = C.RunConfig(**{**cfg.__dict__, "model": Model(epsilon=2.0)})
    a, b = (C.run_compression(c, tmp_path / n, packing_cache=cache, log=lambda *a: None, progress=False)
            for c, n in ((two, "two"), (one, "one")))
    base = C.run_compression(cfg, tmp_path / "base", packing_cache=cache, log=lambda *a: None, progress=False)
    col = "stress_zz [epsilon/sigma^3]"
    np.testing.assert_allclose(a[col], b[col], rtol=2e-3, atol=1e-3)
    assert np.abs(a[col] - base[col]).max() > 0.1  # and it is not the base model's run
    assert a["model_key"].iloc[0] != b["model_key"].iloc[0]


def test_protocol_step_counts_follow_the_time_step():
    """Protocol files count steps at dt = 0.001 tau; at another dt the same simulated times come out."""
    from riceomm.protocols.sweep import Protocol

    base = Protocol("sim1").configs(EngineSettings(platform="Reference"))[0].compression
    fast = Protocol("sim1").configs(EngineSettings(platform="Reference", dt=0.002))[0].compression
    assert (base.total_steps, base.output_interval, base.rescale_interval) == (400_000, 1000, 10)
    assert (fast.total_steps, fast.output_interval, fast.rescale_interval) == (200_000, 500, 5)
    # explicit overrides are steps of the run's own dt
    over = Protocol("sim1").configs(EngineSettings(platform="Reference", dt=0.002), overrides={"total_steps": 777})
    assert over[0].compression.total_steps == 777 and over[0].compression.output_interval == 500


@pytest.mark.parametrize("damage", ["truncate", "random"])
def test_a_damaged_checkpoint_is_moved_aside_and_the_run_done_again(tmp_path, cache, finished_run, monkeypatch,
                                                                     damage):
    """A truncated or overwritten checkpoint is found by its checksum, not reported as a blow-up: the
    run's files go to damaged-*/ (kept) and the run is made again, equal to the uninterrupted one."""
    _, reference = finished_run
    interrupt_at_step_300(tmp_path, cache, monkeypatch)
    ck = tmp_path / "checkpoint.chk"
    data = ck.read_bytes()
    ck.write_bytes(data[: len(data) // 3] if damage == "truncate" else np.random.default_rng(1).bytes(len(data)))
    said = []
    done = C.run_compression(small_config(), tmp_path, packing_cache=cache, log=said.append, progress=False)
    assert any("checkpoint.chk is damaged" in s for s in said), said
    assert list(tmp_path.glob("damaged-*/checkpoint.chk"))
    np.testing.assert_allclose(done["stress_zz [epsilon/sigma^3]"], reference["stress_zz [epsilon/sigma^3]"],
                               rtol=1e-6, atol=1e-8)


def test_a_trajectory_short_of_its_checkpoint_is_moved_aside_and_the_run_done_again(tmp_path, cache, finished_run,
                                                                                    monkeypatch):
    """The raw frames file cut short (a machine's end between a frame and the checkpoint's write)
    cannot resume: moved aside with the rest, the run made again."""
    _, reference = finished_run
    interrupt_at_step_300(tmp_path, cache, monkeypatch)
    raw = tmp_path / "trajectory.frames"
    raw.write_bytes(raw.read_bytes()[:-100])  # the third frame's record cut short
    said = []
    done = C.run_compression(small_config(), tmp_path, packing_cache=cache, log=said.append, progress=False)
    assert any("trajectory.frames holds 2 of the checkpoint's 3 frames" in s for s in said), said
    assert list(tmp_path.glob("damaged-*/trajectory.frames"))
    pd.testing.assert_frame_equal(done, reference)
    assert md.load(str(tmp_path / "trajectory.h5")).n_frames == 5


def test_a_run_begun_with_an_hdf5_trajectory_only_resumes(tmp_path, cache, finished_run, monkeypatch):
    """A run folder of before the raw frames file (its trajectory appended to trajectory.h5 in place)
    resumes: the frames are read from the HDF5 file, and the run ends as the uninterrupted one."""
    out, reference = finished_run
    interrupt_at_step_300(tmp_path, cache, monkeypatch)
    (tmp_path / "trajectory.frames").unlink()
    done = C.run_compression(small_config(), tmp_path, packing_cache=cache, log=lambda *a: None, progress=False)
    pd.testing.assert_frame_equal(done, reference)
    a, b = md.load(str(tmp_path / "trajectory.h5")), md.load(str(out / "trajectory.h5"))
    assert a.n_frames == 5
    np.testing.assert_array_equal(a.xyz, b.xyz)
    np.testing.assert_array_equal(a.unitcell_lengths, b.unitcell_lengths)


def test_a_finished_run_with_a_changed_trajectory_is_done_again(tmp_path, cache, finished_run):
    """A finished run's trajectory is checksummed: changed, it is not reused but moved aside."""
    out, reference = finished_run
    C.run_compression(small_config(), tmp_path, packing_cache=cache, log=lambda *a: None, progress=False)
    h5 = tmp_path / "trajectory.h5"
    data = bytearray(h5.read_bytes())
    data[-200] ^= 0xFF
    h5.write_bytes(bytes(data))
    said = []
    done = C.run_compression(small_config(), tmp_path, packing_cache=cache, log=said.append, progress=False)
    assert any("trajectory.h5 is missing or was changed after the run finished" in s for s in said), said
    assert list(tmp_path.glob("damaged-*/trajectory.h5"))
    pd.testing.assert_frame_equal(done, reference)


def test_a_frames_row_cut_inside_its_step_still_resumes(tmp_path, cache, finished_run, monkeypatch):
    """A kill inside the next row's first fields (a short row whose step reads as a small number)
    is not a frame: the run resumes and ends as the uninterrupted one."""
    _, reference = finished_run
    interrupt_at_step_300(tmp_path, cache, monkeypatch)
    csv_path = tmp_path / "frames.csv"
    first = csv_path.read_text().splitlines()[1].split(",")
    step_at = C.COLUMNS.index("step")
    csv_path.write_text(csv_path.read_text() + ",".join(first[:step_at] + ["3"]))
    said = []
    done = C.run_compression(small_config(), tmp_path, packing_cache=cache, log=said.append, progress=False)
    assert not list(tmp_path.glob("damaged-*")), said
    pd.testing.assert_frame_equal(done, reference)


def test_a_failing_trajectory_write_does_not_hide_why_the_run_stopped(tmp_path, cache, monkeypatch):
    """The HDF5 file cannot be written as a run stops: the run's own error is the one raised, the
    write's is logged, the frames file is kept and no temporary file is left."""
    import riceomm.io as io

    class Broken:
        def __init__(self, path, mode):
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(io.md.formats, "HDF5TrajectoryFile", Broken)
    said = []
    interrupt_at_step_300(tmp_path, cache, monkeypatch, log=said.append)
    assert any("cannot write" in s and "trajectory.h5 from trajectory.frames (its frames are kept)" in s
               and "No space left" in s for s in said), said
    assert io.Hdf5Trajectory.frames_on_disk(tmp_path / "trajectory.h5") == 3
    assert not list(tmp_path.glob("*.tmp.h5"))


def test_a_finished_run_keeps_no_frames_file_and_the_analysis_names_a_run_in_progress(tmp_path, cache,
                                                                                     finished_run, monkeypatch):
    from riceomm.analysis.run_folder import load_run

    out, df = finished_run
    (out / "trajectory.frames").write_bytes(b"left by a kill after run.json was written")
    again = C.run_compression(small_config(), out, packing_cache=cache, log=lambda *a: None, progress=False)
    pd.testing.assert_frame_equal(again, df)
    assert not (out / "trajectory.frames").exists()
    interrupt_at_step_300(tmp_path, cache, monkeypatch)
    (tmp_path / "trajectory.h5").unlink()  # as after a SIGKILL: no close()
    with pytest.raises(ValueError, match="no trajectory.h5 yet: the run is going on or was killed"):
        load_run(tmp_path)


def test_cross_sections_of_a_run(finished_run, tmp_path, capsys):
    """Fig. 12's picture: one bead on the plane is a disc of the contact radius (porosity 1 - pi R^2 / A,
    to the raster's resolution); the command draws a run's slices and prints their pore fractions."""
    from riceomm.analysis.sections import BEAD_DIAMETER, porosity, slice_discs
    from riceomm.cli import main

    box = np.array([10.0, 10.0, 10.0])
    c, r, g = slice_discs(np.array([[5.0, 5.0, 3.0], [1.0, 1.0, 8.0]]), np.array([0, 1]), box, 3.0)
    assert len(r) == 1 and abs(r[0] - BEAD_DIAMETER / 2) < 1e-12 and g.tolist() == [0]
    assert abs(porosity(c, r, box, pixels=400) - (1 - np.pi * r[0] ** 2 / 100)) < 2e-3
    out, _ = finished_run
    assert main(["sections", str(out), "--strains", "0,0.3", "--heights", "0.5", "--out", str(tmp_path / "s.png")]) == 0
    lines = [x for x in capsys.readouterr().out.splitlines() if "pore fraction" in x]
    assert len(lines) == 2 and all(0 < float(x.split()[-1]) < 1 for x in lines)
    assert (tmp_path / "s.png").stat().st_size > 5000
    assert main(["sections", str(tmp_path), "--out", str(tmp_path / "x.png")]) == 2  # not a run folder


def test_protocol_plot_legends_carry_the_swept_value_and_its_unit():
    from riceomm.protocols.runner import _point_label
    from riceomm.protocols.sweep import Protocol

    proto = Protocol("sim1", "quick")
    label = _point_label(proto, proto.configs(EngineSettings(platform="Reference")))
    assert label("K10") == "K = 10 epsilon/rad^2" and label("K1000") == "K = 1000 epsilon/rad^2"
    assert label("unknown-run") == "unknown-run"


@pytest.mark.skipif("CPU" not in PLATFORMS, reason="the CPU platform's thread count")
def test_one_seed_gives_one_run_at_any_thread_count(tmp_path):
    """The same seed on one and on two CPU threads, each building its own packing: the packings and
    every frame of the runs should be bit-identical."""
    frames, packs = [], []
    for threads in (1, 2):
        base = small_config(platform="CPU")
        cfg = C.RunConfig(**{**base.__dict__, "engine": EngineSettings(platform="CPU", threads=threads)})
        cache = tmp_path / f"packings{threads}"
        df = C.run_compression(cfg, tmp_path / f"run{threads}", packing_cache=cache, log=lambda *a: None,
                               progress=False)
        frames.append(df)
        (pack,) = sorted(cache.glob("*.npz"))
        packs.append(np.load(pack)["positions"])
    assert np.array_equal(packs[0], packs[1])
    pd.testing.assert_frame_equal(frames[0], frames[1], check_exact=True)
