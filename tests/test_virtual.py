"""Virtual lab tests (riceomm.virtual): inflection point, single grain, adhesion, moulding, protocol files.

Physics the model guarantees, not tuned numbers: the single-grain modulus rises with K; the
pull-off force rises with epsilon and vanishes for the purely repulsive cutoff; a higher moulding
stress leaves less void. Small grains (40 beads) on the CPU platform keep the file near a minute.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from riceomm.cli import main
from riceomm.effects import Model
from riceomm.engine import EngineSettings, SimulationBlewUpError
from riceomm.model.grain import GrainSpec, build_grain
from riceomm.protocols.sweep import Protocol
from riceomm.virtual import adhesion as adhesion_module
from riceomm.virtual.adhesion import PARAMS as ADHESION_PARAMS
from riceomm.virtual.adhesion import adhesion_test, five_grain_layout, placed_layout, placement_draws
from riceomm.virtual.inflection import inflection_point
from riceomm.virtual.molding import compression_rate, initial_free_volume
from riceomm.virtual.params import resolve
from riceomm.virtual.registry import BASE_COLUMNS, VIRTUAL_TESTS, run_virtual_protocol
from riceomm.virtual.single_grain import single_grain_test

CPU = EngineSettings(platform="CPU")
QUIET = dict(log=lambda *a: None)
WCA = 2 ** (1 / 6) * (1 + 1e-12)


# ---- inflection point (Fig. 2 definition) -------------------------------------------------

def test_inflection_of_a_cubic_is_its_analytic_point():
    x = np.linspace(0, 0.8, 41)
    y = 3 * x - 10 * x**2 + 15 * x**3          # d2 = -20 + 90 x: concave -> convex at 2/9
    r = inflection_point(x, y)
    assert r.found and r.strain == pytest.approx(2 / 9, abs=2e-3)
    assert r.stress == pytest.approx(np.interp(r.strain, x, y), rel=1e-2)


def test_inflection_is_robust_to_noise_and_ignores_a_convex_start():
    rng = np.random.default_rng(7)
    x = np.linspace(0, 0.8, 41)
    y = 3 * x - 10 * x**2 + 15 * x**3
    found = [inflection_point(x, y + rng.normal(0, 0.01, x.size)).strain for _ in range(10)]
    assert np.all(np.abs(np.array(found) - 2 / 9) < 0.05)
    # convex (Hertz-like) start, then concave, then convex from 0.6: the inflection is the second turn
    xs = np.linspace(0, 1, 101)
    f = np.where(xs < 0.1, 0.5 * xs**2 / 0.1, 0.05 + (xs - 0.1)) - 0.8 * np.clip(xs - 0.1, 0, None) ** 2 \
        + 3 * np.clip(xs - 0.6, 0, None) ** 3
    assert inflection_point(xs, f).strain == pytest.approx(0.6 + 1.6 / 18, abs=0.02)


@pytest.mark.parametrize("curve", [np.sqrt, lambda x: 1 - np.exp(-5 * x), lambda x: np.exp(3 * x),
                                   lambda x: 2 * x + np.random.default_rng(1).normal(0, 0.01, x.size)])
def test_no_inflection_gives_nan(curve):
    x = np.linspace(0, 0.8, 41)
    r = inflection_point(x, curve(x))
    assert not r.found and np.isnan(r.strain) and np.isnan(r.stress)


# ---- single grain -------------------------------------------------------------------------

def test_single_grain_modulus_rises_with_K_and_rows_have_units(tmp_path):
    base = dict(n_beads=40, max_strain=0.3, strain_step=0.05)
    rows = {K: {r["observable"]: r for r in single_grain_test(base, tmp_path / f"K{K}", CPU, model=Model(K=K), **QUIET)}
            for K in (50.0, 200.0)}
    e50, e200 = (rows[K]["grain_apparent_modulus"]["value"] for K in (50.0, 200.0))
    assert 0 < e50 < e200
    assert rows[50.0]["grain_apparent_modulus"]["unit"] == "epsilon/sigma^3"
    assert rows[50.0]["grain_inflection_strain"]["unit"] == "1"
    assert rows[50.0]["grain_inflection_found"]["value"] in (0.0, 1.0)
    curve = pd.read_csv(tmp_path / "K50.0" / "curve.csv")
    assert curve["strain"].max() == pytest.approx(0.3)


# ---- adhesion -----------------------------------------------------------------------------

ADHESION_SMALL = dict(n_beads=40, preload=100.0, approach_speed=0.5, hold_time=1.0, pull_speed=0.4,
                      max_pull_distance=4.0)


def test_each_seed_places_the_top_grain_anew_within_its_stated_bounds():
    # version 3: the seed shifts the top grain in a disc of radius placement_offset x its width and turns it
    # about z by an angle within +-placement_angle [degree] (so the seeds sample the start's variability); the
    # same seed, the same placement; the layer untouched, the top grain the same grain turned by that angle
    # about its centre, one gap above the layer
    grain = build_grain(GrainSpec(water_ratio=1.4, n_beads=125))
    nb, width = grain.n_beads, np.ptp(grain.positions[:, 1])
    x0 = grain.positions - grain.positions.mean(axis=0)
    p = resolve(ADHESION_PARAMS, {}, "adhesion")
    assert (p["placement_offset"], p["placement_angle"]) == (0.3, 10.0)
    base, _ = five_grain_layout(grain, p["gap"], 2.5, 12.0)
    shifts, angles = [], []
    for seed in range(1, 41):
        pos, _, shift, angle, draws = placed_layout(grain, dict(p, seed=seed), 2.5, 12.0)
        assert draws == 1                                                            # none beyond the layer
        assert np.hypot(*shift) <= 0.3 * width and abs(angle) <= np.deg2rad(10.0)
        shifts.append(shift)
        angles.append(angle)
        top, layer = pos[4 * nb:], pos[:4 * nb]
        rel = base[:4 * nb] - base[:4 * nb].mean(axis=0)
        np.testing.assert_allclose(layer - layer.mean(axis=0), rel, atol=1e-9)      # the layer as before
        c, s = np.cos(angle), np.sin(angle)
        turned = np.column_stack([c * x0[:, 0] - s * x0[:, 1], s * x0[:, 0] + c * x0[:, 1], x0[:, 2]])
        np.testing.assert_allclose(top - top.mean(axis=0), turned, atol=1e-9)        # turned by +angle about z
        assert top[:, 2].min() - layer[:, 2].max() == pytest.approx(p["gap"], abs=1e-9)
        np.testing.assert_allclose((top.mean(axis=0) - layer.mean(axis=0))[:2], shift, atol=1e-9)
    shifts = np.array(shifts)
    assert len({tuple(np.round(s, 12)) for s in shifts}) == 40                      # every seed its own
    assert np.hypot(*shifts.T).max() > 0.2 * width and np.ptp(angles) > np.deg2rad(12)  # it uses its range
    again = placed_layout(grain, dict(p, seed=7), 2.5, 12.0)
    np.testing.assert_array_equal(again[0], placed_layout(grain, dict(p, seed=7), 2.5, 12.0)[0])
    fixed = placed_layout(grain, dict(p, seed=7, placement_offset=0.0, placement_angle=0.0), 2.5, 12.0)
    np.testing.assert_array_equal(fixed[0], base)                                   # version 2's layout
    assert np.all(next(placement_draws(-3, 1.0, 10.0))[0] == next(placement_draws(-3, 1.0, 10.0))[0])


def test_a_placement_beyond_the_layer_is_drawn_again_or_refused(monkeypatch):
    # the whole grain's offset (placement_offset 1) puts a third of the first draws beyond the layer's x-y
    # extent: those seeds draw again and end over the layer; with one draw allowed the test says why it stops
    grain = build_grain(GrainSpec(water_ratio=1.4, n_beads=125))
    nb = grain.n_beads
    p = resolve(ADHESION_PARAMS, {"placement_offset": 1.0}, "adhesion")
    redrawn = 0
    for seed in range(1, 21):
        pos, _, _, _, draws = placed_layout(grain, dict(p, seed=seed), 2.5, 12.0)
        redrawn += draws > 1
        lo, hi = pos[:4 * nb, :2].min(axis=0), pos[:4 * nb, :2].max(axis=0)
        assert np.all(pos[4 * nb:, :2] >= lo) and np.all(pos[4 * nb:, :2] <= hi)
    assert redrawn >= 3
    bad = next(s for s in range(1, 21) if placed_layout(grain, dict(p, seed=s), 2.5, 12.0)[4] > 1)
    monkeypatch.setattr(adhesion_module, "PLACEMENT_TRIES", 1)
    with pytest.raises(ValueError, match="placement_offset 1.0 and placement_angle 10.0 put the top grain beyond"):
        placed_layout(grain, dict(p, seed=bad), 2.5, 12.0)


def test_a_top_grain_beside_the_layer_is_told_from_one_pressed_into_its_groove():
    grain = build_grain(GrainSpec(water_ratio=1.4, n_beads=125))
    nb = grain.n_beads
    pos, _ = five_grain_layout(grain, 2 ** (1 / 6), 2.5, 12.0)
    top, bottom = np.arange(4 * nb, 5 * nb), np.arange(4 * nb)
    assert adhesion_module.off_layer(pos, top, bottom) is None
    pressed = pos.copy()
    pressed[top, 2] -= 2.0                                   # sunk a grain's thickness into the groove
    assert adhesion_module.off_layer(pressed, top, bottom) is None
    for axis, span in ((1, np.ptp(pos[bottom, 1])), (0, np.ptp(pos[bottom, 0]))):
        beside = pos.copy()
        beside[top, axis] += 0.5 * span + 2.0                # off the layer's edge, at its height
        beside[top, 2] -= 3.0
        assert adhesion_module.off_layer(beside, top, bottom)
    below = pos.copy()
    below[top, 2] -= 4.0                                     # through the layer
    assert adhesion_module.off_layer(below, top, bottom)


def test_pull_off_force_vanishes_for_the_purely_repulsive_cutoff(tmp_path):
    rows = {r["observable"]: r for r in adhesion_test(ADHESION_SMALL, tmp_path, CPU, model=Model(cutoff=WCA), **QUIET)}
    assert rows["pull_off_force"]["unit"] == "epsilon/sigma"
    assert rows["pull_off_force"]["value"] < 1.0           # vs ~50-200 epsilon/sigma with attraction
    assert rows["detached"]["value"] == 1.0
    assert rows["preload_force"]["value"] > 0.5 * ADHESION_SMALL["preload"]
    trace = pd.read_csv(tmp_path / "trace.csv")
    assert set(trace["phase"]) == {"approach", "hold", "pull"}
    result = json.loads((tmp_path / "result.json").read_text())
    assert set(result["kinetic_temperature_mean [epsilon/k_B]"]) == {"approach", "hold", "pull"}


def test_adhesion_trace_temperature_is_the_set_one_after_a_long_relaxation(tmp_path):
    # equipartition under Langevin NVT: 2 KE / dof of the 200 beads before the plunger touches,
    # after 8 tau (4 relaxation times 1/friction), is the set temperature within its sampling noise
    params = dict(ADHESION_SMALL, relax_time=8.0, hold_time=0.2, max_pull_distance=0.5)
    adhesion_test(params, tmp_path, CPU, model=Model(cutoff=WCA), **QUIET)
    trace = pd.read_csv(tmp_path / "trace.csv")
    first = trace["kinetic_temperature [epsilon/k_B]"].iloc[:5].mean()  # 0.1 tau
    assert abs(first / CPU.temperature - 1) < 0.15


def test_cli_virtual_adhesion_quick_and_pull_off_rises_with_epsilon(tmp_path):
    assert main(["protocol", "virtual_adhesion", "--scale", "quick", "--out", str(tmp_path), "--no-progress"]) == 0
    out = tmp_path / "virtual_adhesion-quick"
    df = pd.read_csv(out / "observables.csv")
    assert list(df.columns) == BASE_COLUMNS + ["epsilon [epsilon]", "preload [epsilon/sigma]"]
    po = df[df["observable"] == "pull_off_force"].set_index("epsilon [epsilon]")["value"]
    assert set(po.index) == {0.5, 2.0}
    assert po[2.0] > po[0.5] > 1.0
    assert set(df.loc[df["observable"] == "pull_off_force", "unit"]) == {"epsilon/sigma"}
    run = json.loads((out / "run.json").read_text())
    assert run["kind"] == "adhesion" and run["scale"] == "quick" and len(run["parameters"]) == 2
    assert all(p["n_beads"] == 40 for p in run["parameters"].values())


# ---- moulding -----------------------------------------------------------------------------

def test_molding_mapping_is_monotonic():
    assert initial_free_volume(20) > initial_free_volume(24) > initial_free_volume(28) > 0
    assert initial_free_volume(24, fill_height_mm=20) == pytest.approx(1 - 24 / (0.845 / 0.7 * np.pi * 4 * 2))
    assert compression_rate(1.0, tau_s=0.1) == pytest.approx(0.005)    # the paper's model rate
    assert compression_rate(10.0, tau_s=0.1) == pytest.approx(10 * compression_rate(1.0, tau_s=0.1))
    with pytest.raises(ValueError, match="fill_mass_g"):
        initial_free_volume(60)


def test_void_fraction_after_molding_falls_as_the_molding_stress_rises(tmp_path):
    toml = tmp_path / "mould_stress.toml"
    toml.write_text("""
name = "mould_stress"
kind = "molding"
system = "quick8"
[run]
n_beads = 40
fill_mass_g = 24.0
speed_mm_s = 1.0
tau_s = 2.0            # s: 1 mm/s -> 0.1 /tau
hold_time = 0.5
release_time = 2.0
final_relax_time = 0.3
[sweep]
molding_stress = [1.0, 8.0]   # epsilon/sigma^3
""")
    proto = Protocol(str(toml))
    df = run_virtual_protocol(proto, tmp_path / "runs", CPU, **QUIET)
    assert list(df.columns) == BASE_COLUMNS + ["molding_stress [epsilon/sigma^3]"]
    v = df[df["observable"] == "void_fraction"].set_index("molding_stress [epsilon/sigma^3]")["value"]
    strain = df[df["observable"] == "molding_strain"].set_index("molding_stress [epsilon/sigma^3]")["value"]
    assert strain[8.0] > strain[1.0]
    assert v[8.0] < v[1.0]
    v0 = df[df["observable"] == "initial_void_fraction"]["value"]
    assert np.all(v < v0.values)                                    # moulding compacts
    units = df.drop_duplicates("observable").set_index("observable")["unit"]
    assert units["void_fraction"] == units["free_volume_fraction"] == units["coordination_number"] == "1"
    assert units["hold_end_stress"] == "epsilon/sigma^3" and units["compression_rate"] == "1/tau"
    cn = df[df["observable"] == "coordination_number"]["value"]
    assert np.all(cn > 0)
    # Fig. 5's quantity: a harder-pressed ball has more contact area per grain (mm^2 via the grain's length)
    area = df[df["observable"] == "contact_area_per_grain"].set_index("molding_stress [epsilon/sigma^3]")["value"]
    assert units["contact_area_per_grain"] == units["contact_area_per_pair"] == "mm^2"
    assert area[8.0] > area[1.0] > 0
    # rerunning reuses the finished points
    again = run_virtual_protocol(Protocol(str(toml)), tmp_path / "runs", CPU, **QUIET)
    pd.testing.assert_frame_equal(again, df)


def test_molding_time_step_is_its_own_and_the_packing_stays_the_engines(tmp_path):
    """``dt`` [tau] steps the moulding (samples fall on multiples of it) while the loose fill is packed
    at the engine's dt: both settings of one seed start from one cached packing."""
    from riceomm.virtual.molding import molding_test
    params = {"n_beads": 40, "fill_mass_g": 24.0, "speed_mm_s": 1.0, "tau_s": 2.0, "molding_stress": 4.0,
              "hold_time": 0.2, "release_time": 0.4, "final_relax_time": 0.1, "relax_time": 0.1, "seed": 3}
    cache = tmp_path / "packings"
    got = {}
    for dt in (None, 0.004):
        out = tmp_path / f"dt{dt}"
        rows = molding_test({**params, **({} if dt is None else {"dt": dt})}, out, CPU, packing_cache=cache, **QUIET)
        trace = pd.read_csv(out / "trace.csv")
        step = dt or CPU.dt
        ticks = trace["time [tau]"].to_numpy() / step
        assert np.allclose(ticks, np.round(ticks), atol=1e-6)  # every sample after a whole number of steps
        got[dt] = ({r["observable"]: r["value"] for r in rows}, json.loads((out / "result.json").read_text()))
    assert len(list(cache.glob("packing-*.npz"))) == 1  # one packing for both
    (a, ra), (b, rb) = got[None], got[0.004]
    assert ra["packing"] == rb["packing"] and a["initial_void_fraction"] == b["initial_void_fraction"]
    assert rb["params"]["dt"] == 0.004 and ra["params"]["dt"] is None
    assert a["void_fraction"] != b["void_fraction"]  # another trajectory
    with pytest.raises(ValueError, match="dt"):
        molding_test({**params, "dt": 0.0}, tmp_path / "bad", CPU, packing_cache=cache, **QUIET)


def test_molding_release_has_its_own_rate_and_says_how_far_it_got(tmp_path):
    """The release's rate is RELEASE_RATE [1/tau] whatever the moulding's (version 1 lifted the lid at the
    moulding rate: a slow moulding stayed loaded through the release); a release cut off by its limit
    is reported (``released`` 0, the stress left, a log line), not passed off as a load-free ball."""
    from riceomm.virtual.molding import RELEASE_RATE, molding_test
    params = {"n_beads": 40, "fill_mass_g": 24.0, "speed_mm_s": 1.0, "tau_s": 2.0, "molding_stress": 4.0,
              "hold_time": 0.2, "release_time": 1.0, "final_relax_time": 0.1, "relax_time": 0.1, "seed": 3}
    assert compression_rate(1.0, 2.0) != RELEASE_RATE
    cache = tmp_path / "packings"
    got, logs = {}, {}
    for name, extra in (("default", {}), ("slow lid", {"release_rate": RELEASE_RATE / 10})):
        lines = []
        rows = molding_test({**params, **extra}, tmp_path / name, CPU, packing_cache=cache, log=lines.append)
        res = json.loads((tmp_path / name / "result.json").read_text())
        got[name], logs[name] = ({r["observable"]: (r["value"], r["unit"]) for r in rows}, res), lines
    (a, ra), (b, rb) = got["default"], got["slow lid"]
    assert ra["release_rate [1/tau]"] == RELEASE_RATE and rb["release_rate [1/tau]"] == RELEASE_RATE / 10
    assert a["molding_strain"] == b["molding_strain"]  # one trajectory up to the release
    assert a["release_duration"][1] == "tau" and a["release_end_stress"][1] == "epsilon/sigma^3"
    # the slow lid leaves the packing loaded: more stress, less spring-back, less void
    assert b["released"][0] == 0.0 and b["release_duration"][0] == pytest.approx(1.0, abs=0.06)
    assert b["release_end_stress"][0] > 0.05 * 4.0
    assert any("released = 0" in line for line in logs["slow lid"])
    assert a["release_end_stress"][0] < b["release_end_stress"][0]
    assert a["spring_back"][0] > b["spring_back"][0] and a["void_fraction"][0] > b["void_fraction"][0]
    assert (a["released"][0] == 1.0) == (a["release_duration"][0] < 1.0)


def test_molding_on_image_shifts_is_the_stacked_copies_and_measures_the_images(tmp_path):
    """A cell that falls below twice the cut-off before max_strain runs as one cell on the pair kernel's
    image shifts (``image_shifts``) instead of copies stacked from the start (the default): without
    noise (kT = 0, velocities zero) the stacked copies stay exact periodic images, so both give the
    same moulding to round-off, measured on the stacked images (a grain touching its own image is a
    contact). An effect on an OpenMM pair force (no image shifts) falls back to the copies, saying so."""
    from riceomm.virtual.molding import molding_test
    cold = EngineSettings(platform="Reference", temperature=0.0)
    params = {"n_beads": 40, "fill_mass_g": 24.0, "speed_mm_s": 2.0, "tau_s": 2.0, "molding_stress": 5.0,
              "hold_time": 0.1, "release_time": 0.2, "final_relax_time": 0.1, "relax_time": 0.1, "seed": 3}
    cache = tmp_path / "packings"
    got = {}
    for name, extra in (("images", {"image_shifts": True}), ("stacked", {})):
        rows = molding_test({**params, **extra}, tmp_path / name, cold, packing_cache=cache, **QUIET)
        got[name] = ({r["observable"]: r["value"] for r in rows},
                     json.loads((tmp_path / name / "result.json").read_text()))
    (a, ra), (b, rb) = got["images"], got["stacked"]
    nz = ra["replicate_z"]
    assert nz >= 2 and ra["image_shifts"] and not rb["image_shifts"]
    assert ra["simulated_grains"] == 8 and rb["simulated_grains"] == ra["n_grains"] == rb["n_grains"] == 8 * nz
    assert ra["final_box [sigma]"][2] < 2 * 2.5 * nz  # the cell went below twice the cut-off
    assert a["molding_strain"] > 0.3 and a["coordination_number"] > 0
    for obs in ("initial_void_fraction", "molding_strain", "final_strain", "free_volume_fraction",
                "coordination_number", "contact_area_per_grain", "molding_stress_reached"):
        assert a[obs] == pytest.approx(b[obs], rel=1e-6, abs=1e-9), obs
    for obs in ("void_fraction", "void_fraction_molded"):  # counted on a grid: round-off flips a point or two
        assert a[obs] == pytest.approx(b[obs], abs=5e-4), obs  # (the seed spread: about 0.01)
    lines = []
    molding_test({**params, "image_shifts": True, "molding_stress": 1.0}, tmp_path / "layer", cold, packing_cache=cache,
                 model=Model(effects=[{"type": "SoftRepulsion", "A": 1.0, "cutoff": 1.42}]), log=lines.append)
    rl = json.loads((tmp_path / "layer" / "result.json").read_text())
    assert not rl["image_shifts"] and rl["simulated_grains"] == rl["n_grains"]
    assert rl["replicate_z"] == nz and any("not riceomm's pair kernel" in line for line in lines)


# ---- protocol files and registry ------------------------------------------------------------

@pytest.mark.parametrize("name,kind", [("virtual_single_grain", "single_grain"), ("virtual_adhesion", "adhesion"),
                                       ("virtual_molding", "molding")])
def test_protocol_files_are_valid(name, kind):
    from riceomm.virtual.params import resolve
    from riceomm.virtual.registry import param_table
    for scale in ("full", "quick"):
        proto = Protocol(name, scale)
        assert proto.kind == kind and kind in VIRTUAL_TESTS
        points = proto.point_params()
        assert len(points) >= 2
        for label, params in points:
            params.pop("seeds", None)
            proto.model(params, label)
            resolve(param_table(kind), params, kind)
    quick = Protocol(name, "quick")
    if kind == "molding":
        assert quick.system == "quick8" and len(quick.points()) == 4
        assert set(Protocol(name).sweep) == {"fill_mass_g", "speed_mm_s"}
    assert Protocol(name).run_params.get("n_beads", 125) == 125    # the paper's grain at full scale


def test_unknown_parameter_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="unknown parameter.*'preloadd'"):
        adhesion_test({"preloadd": 1.0}, tmp_path, CPU, **QUIET)
    assert main(["protocol", "virtual_single_grain", "--scale", "quick", "--steps", "10",
                 "--out", str(tmp_path)]) == 2


def test_replicate_seeds_give_one_row_per_seed(tmp_path):
    toml = tmp_path / "sg.toml"
    toml.write_text('kind = "single_grain"\n[run]\nn_beads = 40\nmax_strain = 0.2\nstrain_step = 0.05\n'
                    'seeds = [1, 2]\n[sweep]\nK = [100.0]\n')
    df = run_virtual_protocol(Protocol(str(toml)), tmp_path, EngineSettings(platform="Reference"), **QUIET)
    mod = df[df["observable"] == "grain_apparent_modulus"]
    assert sorted(mod["seed"]) == [1, 2]
    # quasi-static on the (deterministic) Reference platform: the same curve for every seed
    assert mod["value"].iloc[0] == pytest.approx(mod["value"].iloc[1], rel=1e-9)


def test_a_still_plunger_holds_the_preload_cool_where_the_old_servo_ran_a_hot_limit_cycle(tmp_path):
    # the approach stops when the contacts carry the preload; the plunger then stays still, so the
    # hold's force is the preload less the contacts' relaxation (125-bead grains at the quick
    # setting: 1.00 +- 0.01 x) and the packing stays near the set temperature. The height servo
    # of METHOD_VERSION 1 (servo = true) steps at its clip in a limit cycle and heats the packing.
    # (the layout centred: this compares ways of holding; at this preload an off-centre 40-bead top grain is
    # pushed off the layer, which has no floor beside it, and the test says so, below)
    params = dict(ADHESION_SMALL, hold_time=2.0, max_pull_distance=0.5, preload=300.0, approach_speed=0.2,
                  placement_offset=0.0, placement_angle=0.0)
    got = {}
    for mode in ("still", "servo"):
        rows = {r["observable"]: r["value"] for r in adhesion_test(dict(params, servo=mode == "servo"),
                                                                    tmp_path / mode, CPU, **QUIET)}
        trace = pd.read_csv(tmp_path / mode / "trace.csv")
        hold = trace[trace["phase"] == "hold"]
        got[mode] = (rows["preload_force"], hold["plunger_z [sigma]"].diff().abs().max(),
                     hold["kinetic_temperature [epsilon/k_B]"].mean() / CPU.temperature,
                     hold["plunger_force [epsilon/sigma]"].std() / params["preload"])
    force, moved, heat, spread = got["still"]
    assert 0.85 < force / params["preload"] < 1.05 and moved == 0.0
    # (with the layout fixed the start is minimised from one layout for every seed, and the minimiser follows
    # the round-off: with the pair kernel's four-lane sums, seeds 1-16 held 1.01-1.36, the scalar sums 1.01-1.29)
    assert heat < 1.45 and spread < 0.1
    assert got["servo"][2] > 1.5 and got["servo"][3] > 2 * spread
    with pytest.raises(ValueError, match="choose one"):
        adhesion_test(dict(ADHESION_SMALL, servo=True, force_hold=True), tmp_path / "bad", CPU, **QUIET)
    # (measured: it slides at every offset 0.1-0.5 of its width tried, still plunger and servo alike)
    with pytest.raises(SimulationBlewUpError, match="(slid off|left) the layer.* lower placement_offset"):
        adhesion_test(dict(params, placement_offset=0.5, placement_angle=10.0), tmp_path / "off", CPU, **QUIET)


@pytest.mark.parametrize("line,msg", [("placement_ofset = 0.2", r"unknown parameter\(s\) \['placement_ofset'\]"),
                                      ("placement_angle = 120.0", r"placement_angle=120.0 is outside \[0, 90\]")])
def test_a_bad_test_parameter_in_a_protocol_file_names_the_file_and_writes_nothing(tmp_path, capsys, line, msg):
    src = (Path(__file__).resolve().parents[1] / "protocols" / "virtual_adhesion.toml").read_text()
    assert "\nsmooth_time = 0.5 " in src
    bad = tmp_path / "virtual_adhesion.toml"
    bad.write_text(src.replace("\nsmooth_time = 0.5 ", f"\n{line}\nsmooth_time = 0.5 ", 1))
    assert main(["protocol", str(bad), "--scale", "quick", "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and re.search(msg, err) and "Traceback" not in err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_force_hold_presses_with_the_preload_and_the_layer_carries_it(tmp_path):
    # a dead weight instead of the still plunger: the applied force is the preload exactly, and the layer's
    # support of the top grain (contact force, compressive negative) balances it on average
    params = dict(ADHESION_SMALL, hold_time=2.0, max_pull_distance=0.5, force_hold=True)
    rows = {r["observable"]: r["value"] for r in adhesion_test(params, tmp_path, CPU, model=Model(cutoff=WCA), **QUIET)}
    assert rows["preload_force"] == pytest.approx(params["preload"])
    trace = pd.read_csv(tmp_path / "trace.csv")
    hold = trace[trace["phase"] == "hold"]
    support = hold["contact_force [epsilon/sigma]"].iloc[len(hold) // 2:].mean()
    assert support == pytest.approx(-params["preload"], rel=0.2)
    with pytest.raises(ValueError, match="force_hold"):
        adhesion_test(dict(ADHESION_SMALL, force_hold=1.0), tmp_path / "bad", CPU, **QUIET)
