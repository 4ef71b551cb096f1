"""analysis/sweep_figure.py: the paper-figure script's archive, onset and trend on synthetic runs."""

import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "analysis" / "sweep_figure.py"
spec = importlib.util.spec_from_file_location("sweep_figure", SCRIPT)
sf = importlib.util.module_from_spec(spec)
spec.loader.exec_module(sf)


def synthetic_runs(values=(0.2, 0.3, 0.4), seeds=(1, 2)):
    """stress = 10 (strain - s0)+ with s0 = value (+0.01 per seed): onset of stress 1 at s0 + 0.1."""
    rows = []
    strain = np.linspace(0, 0.8, 161)
    for v in values:
        for s in seeds:
            s0 = v + 0.01 * s
            for k, e in enumerate(strain):
                row = {c: 0.0 for c in sf.ARCHIVED}
                row.update({"step": k, "strain": e, sf.STRESS: 10 * max(0.0, e - s0), "value": v, "seed": s})
                rows.append(row)
    return pd.DataFrame(rows)


def test_onset_strain_and_its_trend_on_known_curves():
    per_run, tr = sf.onset(synthetic_runs(), [1.0, 100.0])
    one = per_run[per_run["threshold [epsilon/sigma^3]"] == 1.0]
    expect = one["value"] + 0.01 * one["seed"] + 0.1
    np.testing.assert_allclose(one["onset_strain"], expect, atol=1e-9)
    row = tr.set_index("threshold [epsilon/sigma^3]").loc[1.0]
    assert row["slope [strain per unit]"] == pytest.approx(1.0, abs=1e-9) and row["runs"] == 6
    assert tr.set_index("threshold [epsilon/sigma^3]").loc[100.0, "runs_never"] == 6  # never reached: counted


def test_archive_round_trip_and_figure_from_archives(tmp_path):
    df = synthetic_runs()
    a, b = tmp_path / "a.csv.gz", tmp_path / "b.csv.gz"
    df[df["value"] < 0.35].to_csv(a, index=False)
    df[df["value"] > 0.35].to_csv(b, index=False)
    back = sf.load(Path(f"{a},{b}"), "free_volume")
    assert back.groupby(["value", "seed"]).ngroups == 6
    out = tmp_path / "fig"
    sf.main([f"{a},{b}", "--param", "free_volume", "--out", str(out), "--onset", "1.0",
             "--archive", str(tmp_path / "all.csv.gz")])
    assert (tmp_path / "fig.png").is_file() and (tmp_path / "fig_onset_trend.csv").is_file()
    assert pd.read_csv(tmp_path / "all.csv.gz").groupby(["value", "seed"]).ngroups == 6
    with pytest.raises(SystemExit, match="more than one archive"):
        sf.load(Path(f"{a},{a}"), "free_volume")


def test_bad_archive_and_onset_inputs_are_refused(tmp_path):
    for argv in (["--onset", "one,two"], ["--archive", str(tmp_path / "x.csv")]):
        with pytest.raises(SystemExit) as e:
            sf.main([str(tmp_path), "--param", "K", "--out", str(tmp_path / "o"), *argv])
        assert e.value.code == 2
    with pytest.raises(SystemExit, match="no such archive"):
        sf.load(Path(str(tmp_path / "none.csv.gz")), "K")


def test_coordination_trend_recovers_a_known_slope(tmp_path):
    df = synthetic_runs()
    df["coordination_number"] = 12.0 - 5.0 * df["value"] + 0.1 * df["seed"] + df["strain"]
    tr = sf.trend(df, [0.5], column="coordination_number").iloc[0]
    assert tr["slope [1 per unit]"] == pytest.approx(-5.0, abs=1e-9)
    assert tr["mean at 0.2"] == pytest.approx(12.0 - 1.0 + 0.15 + 0.5, abs=1e-9)
    assert tr["spearman_rho"] == pytest.approx(-0.94, abs=0.02)  # seed offsets break ties, not the order
    df.to_csv(tmp_path / "a.csv.gz", index=False)
    sf.main([str(tmp_path / "a.csv.gz"), "--param", "K", "--out", str(tmp_path / "o"), "--cn-strains", "0.5"])
    assert (tmp_path / "o_cn_trend.csv").is_file()


def test_an_archive_with_the_same_frames_is_not_rewritten(tmp_path):
    src, arch = tmp_path / "src.csv.gz", tmp_path / "arch.csv.gz"
    synthetic_runs().to_csv(src, index=False)
    argv = [str(src), "--param", "K", "--out", str(tmp_path / "o"), "--archive", str(arch)]
    sf.main(argv)
    first = arch.read_bytes()
    import time
    time.sleep(1.1)  # a gzip time stamp would differ
    sf.main(argv)
    assert arch.read_bytes() == first
    pd.concat([synthetic_runs(), synthetic_runs(values=(0.5,))]).to_csv(src, index=False)
    sf.main(argv)
    assert pd.read_csv(arch).groupby(["value", "seed"]).ngroups == 8  # new frames: rewritten
