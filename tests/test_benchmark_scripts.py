"""The benchmark scripts' cheap parts (their runs are too long for the test budget): configurations they
build and their command lines, so that a change of the package's API breaks a test, not a benchmark."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _script(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_equivalence_builds_its_runs_at_the_asked_corner():
    eq = _script("equivalence")
    from riceomm.protocols.sweep import load_system

    grain, packing = load_system("quick8")
    cfg = eq.make_config("harmonic-nb-dt0.004", 2, grain, packing, 100.0, 0.05, 0.5, 1, epsilon=2.0)
    assert cfg.model.epsilon == 2.0 and cfg.model.K == 100.0 and cfg.seed == 2
    assert cfg.engine.dt == 0.004 and cfg.compression.rescale_interval == round(eq.RESCALE_TAU / 0.004)
    ref = eq.make_config("reference", 1, grain, packing, 100.0, 0.05, 0.5, 1)
    assert ref.engine.bonds == "constraints" and ref.model.epsilon == 1.0
    with pytest.raises(SystemExit) as e:
        eq.main(["--help"])
    assert e.value.code == 0
    for bad in (["--reference", "nosuch"], ["--epsilon", "-1"], ["--free-volume", "1.5"]):
        with pytest.raises(SystemExit) as e:  # refused before any run
            eq.main([*bad, "--out", "/nonexistent/never-written"])
        assert e.value.code == 2
    assert not Path("/nonexistent").exists()


def test_adhesion_history_refuses_bad_arguments_before_any_run(tmp_path):
    ah = _script("adhesion_history")
    for bad in (["--preloads", "40,x"], ["--preloads", "-40"], ["--strength", "0"], ["--water-ratio", "2.0"]):
        with pytest.raises(SystemExit) as e:
            ah.main([*bad, "--json", str(tmp_path / "never.json")])
        assert e.value.code != 0
    assert not (tmp_path / "never.json").exists()
    assert ah.LoadHistoryAdhesion.update is ah._update  # the wrapper is not left on the class


def test_state_pair_cost_refuses_bad_arguments_before_any_run(tmp_path):
    sp = _script("state_pair_cost")
    for bad in (["--effects", "NoSuch=1"], ["--effects", "ContactDamping=1"], ["--effects", "CapillaryBridge=x"],
                ["--preloads", "40,-1"], ["--preloads", "forty"], ["--seeds", "0"]):
        with pytest.raises(SystemExit) as e:
            sp.main([*bad, "--json", str(tmp_path / "never.json")])
        assert e.value.code not in (0, None), bad
    assert not (tmp_path / "never.json").exists()
    assert sp.parse_effects("LoadHistoryAdhesion=3.75,CapillaryBridge") == [("LoadHistoryAdhesion", 3.75),
                                                                            ("CapillaryBridge", 1.0)]
    assert sp.parse_effects("PlasticCreep=2") == [("PlasticCreep", 2.0)]  # its own C++ angles


def test_crn_efficiency_is_zero_for_a_shift_and_near_one_for_independent_noise(tmp_path, capsys):
    ce = _script("crn_efficiency")
    import numpy as np
    import pandas as pd

    rng = np.random.default_rng(4)
    seeds, masses = np.arange(1, 41), [20.0, 24.0]
    rows = [(m, s, v) for m in masses for s, v in zip(seeds, rng.normal(0.2, 0.02, len(seeds)))]
    base = pd.DataFrame(rows, columns=["fill_mass_g", "seed", "value"]).assign(observable="rice_ball_void_fraction")
    for name, cand in {"Shift": base.assign(value=base["value"] + 0.01),
                       "Fresh": base.assign(value=rng.normal(0.21, 0.02, len(base)))}.items():
        (tmp_path / f"candidate-{name}").mkdir()
        cand.to_csv(tmp_path / f"candidate-{name}" / "simulated.csv", index=False)
    (tmp_path / "base").mkdir()
    pd.concat([base, pd.DataFrame({"observable": ["modulus"], "seed": [0], "value": [70.0]})]).to_csv(
        tmp_path / "base" / "simulated.csv", index=False)
    assert ce.main([str(tmp_path), "--json", str(tmp_path / "crn.json")]) == 0
    got = {r["candidate"]: r for r in __import__("json").loads((tmp_path / "crn.json").read_text())["rows"]}
    assert got["Shift"]["r"] > 0.999 and got["Shift"]["var_ratio"] < 1e-12 and got["Shift"]["pairs"] == 80
    assert abs(got["Fresh"]["r"]) < 0.35 and 0.7 < got["Fresh"]["var_ratio"] < 1.3
    with pytest.raises(SystemExit) as e:
        ce.main([str(tmp_path / "nosuch")])
    assert e.value.code == 2


def test_molding_run_cost_refuses_bad_arguments_before_any_run(tmp_path):
    mrc = _script("molding_run_cost")
    for bad in (["--models", "nosuch"], ["--models", ","], ["--mass", "5"], ["--threads", "0"]):
        with pytest.raises(SystemExit) as e:
            mrc.main([*bad, "--work", str(tmp_path / "never")])
        assert e.value.code == 2
    assert not (tmp_path / "never").exists()


def test_pair_list_build_times_real_builds_and_refuses_bad_arguments(tmp_path, capsys):
    plb = _script("pair_list_build")
    for bad in (["--grids", "2,2"], ["--grids", "a,b,c"], ["--grids", "0,1,1"], ["--density", "5"],
                ["--repeats", "1"]):
        with pytest.raises(SystemExit) as e:
            plb.main(bad)
        assert e.value.code not in (0, None)
    out = tmp_path / "build.json"
    assert plb.main(["--grids", "2,2,2", "--repeats", "3", "--json", str(out)]) == 0
    row = json.loads(out.read_text())["rows"][0]
    assert row["beads"] == 1000 and row["pairs in list"] > 1000 and row["build [ms]"] > 0
