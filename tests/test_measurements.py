"""The packaged paper measurements, their validator, and the ``measurements`` subcommand."""

import argparse
import json
import math
import os
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from riceomm.measurements import (
    CURVE_OBSERVABLES,
    OBSERVABLES,
    REQUIRED_COLUMNS,
    MeasurementFileError,
    combine,
    get_range,
    load_all,
    load_measurements,
    load_paper_measurements,
    select,
    validate,
)
from riceomm.measurements.cli import register, run

REPO = Path(__file__).resolve().parents[1]
PAPER = Path(os.environ.get("RICEOMM_PAPER",
                            REPO.parent / "shared" / "paper" / "rice-ball-coarse-grained-dynamics.txt"))


@pytest.fixture(scope="module")
def paper():
    return load_paper_measurements()


def one(df, observable, **cond):
    rows = select(df, observable, **cond)
    assert len(rows) == 1, rows
    return rows.iloc[0]


# --- content -------------------------------------------------------------------------------------

@pytest.mark.parametrize("observable, cond, mean, sd", [
    ("rice_ball_void_fraction", dict(table=3, fill_mass_g=24, speed_mm_s=1), 0.330, 0.021),
    ("grain_adhesion_force", dict(water_ratio=1.4, preload_mN=80), 0.10, 0.01),
    ("grain_major_axis_longitudinal", dict(water_ratio=1.6), 8.76, 0.19),
    ("grain_apparent_modulus", dict(water_ratio=1.2), 100.4, 4.2),
    ("rice_ball_void_fraction", dict(table=4, water_ratio=1.2, fill_mass_g=20), 0.423, 0.009),
    ("rice_ball_bulk_density_high", {}, 0.87, 0.02),
])
def test_sample_values(paper, observable, cond, mean, sd):
    r = one(paper, observable, **cond)
    assert r["mean"] == pytest.approx(mean) and r["sd"] == pytest.approx(sd)
    assert r["sd_reported"]
    assert r["unit"] == OBSERVABLES[observable][0]


def test_missing_sd_is_nan_not_zero(paper):
    r = one(paper, "rice_ball_coordination_number", table=5, fill_mass_g=20, speed_mm_s=0.1)
    assert r["mean"] == 6 and math.isnan(r["sd"]) and not r["sd_reported"]
    assert r["significance_group"] == "abcde" and r["n"] == 5
    assert not (paper["sd"] == 0).any()
    assert (paper["sd_reported"] == paper["sd"].notna()).all()


def test_row_counts_per_table(paper):
    counts = paper.groupby("table").size().to_dict()
    assert counts == {1: 9, 2: 9, 3: 25, 4: 9, 5: 25, 6: 9}
    assert (paper.loc[paper["table"].notna(), "n"] == 5).all()


def test_text_values(paper):
    mc = select(paper, "cooked_rice_moisture_content").sort_values("water_ratio")
    assert list(mc["mean"]) == [52.33, 57.89, 61.02] and mc["sd"].isna().all()
    assert one(paper, "polished_rice_moisture_content")["mean"] == 12.88
    assert list(select(paper, "grain_apparent_modulus").sort_values("water_ratio")["mean"]) == [
        100.4, 70.0, 60.8]
    assert get_range(paper, "rice_ball_inflection_strain") == (0.2, 0.3)
    assert get_range(paper, "molding_stress") == (2, 5)
    assert get_range(paper, "rice_ball_bulk_density") == (0.82, 0.87)
    assert one(paper, "rice_ball_bulk_density_low")["sd"] == 0.01


def test_adhesion_recorded_in_newton_with_reason(paper):
    t2 = paper[paper["table"] == 2]
    assert (t2["unit"] == "N").all() and t2["note"].str.contains("kN").all()


def test_every_observable_used_and_units_match(paper):
    # the paper prints no curve as numbers: the curve observables are for users' files
    assert set(paper["observable"]) == set(OBSERVABLES) - set(CURVE_OBSERVABLES)
    for obs, unit in zip(paper["observable"], paper["unit"]):
        assert OBSERVABLES[obs][0] == unit


def test_table3_and_table4_agree_at_water_ratio_1_4(paper):
    for fm, sp in [(20, 10), (24, 1), (28, 0.1)]:
        a = one(paper, "rice_ball_void_fraction", table=3, fill_mass_g=fm, speed_mm_s=sp)
        b = one(paper, "rice_ball_void_fraction", table=4, fill_mass_g=fm, speed_mm_s=sp,
                water_ratio=1.4)
        assert (a["mean"], a["sd"]) == (b["mean"], b["sd"])


# --- every table cell against an independent parse of the paper text ----------------------------

CELL = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*(?:±\s*(\d+(?:\.\d+)?))?\s*(?:\^\{?([a-z]+)\}?)?\s*$")
CAPTION = re.compile(r"(?:^|\*\*)Table (\d)\.(?:\*\*)?\s", re.M)
AXES = ["grain_major_axis_longitudinal", "grain_major_axis_transverse", "grain_minor_axis_transverse"]


def parse_paper_tables(text):
    """{table: [(row keys, column key, mean str, sd str|None, letters)]} from the paper's text."""
    tables = {}
    for m in CAPTION.finditer(text):
        block = text[m.end():].split("Mean ± standard deviation", 1)[0]
        lines = [ln for ln in block.splitlines() if "\t" in ln]
        cols = [c.strip() for c in lines[0].split("\t")[1:]]      # Table 1: axis names
        cells = []
        for ln in lines[1:]:
            parts = ln.split("\t")
            if parts[0].strip() == "":                            # header of the value columns
                cols = [c.strip() for c in parts if c.strip()]
                continue
            nkey = len(parts) - len(cols)
            for col, txt in zip(cols, parts[nkey:]):
                c = CELL.match(txt)
                assert c, f"Table {m.group(1)}: cannot parse {txt!r}"
                cells.append((tuple(parts[:nkey]), col, c.group(1), c.group(2), c.group(3) or ""))
        tables[int(m.group(1))] = cells
    return tables


def _cond(table, keys, col):
    """Paper table cell -> (observable, select() conditions)."""
    if table == 1:
        return AXES[["Major axis of longitudinal", "Major axis of transverse",
                     "Minor axis of transverse"].index(col.split(" section")[0])], \
            dict(water_ratio=float(keys[0]))
    if table == 2:
        return "grain_adhesion_force", dict(water_ratio=float(keys[0]), preload_mN=float(col))
    obs = "rice_ball_void_fraction" if table in (3, 4) else "rice_ball_coordination_number"
    if table in (3, 5):
        return obs, dict(water_ratio=1.4, fill_mass_g=float(keys[0]), speed_mm_s=float(col))
    return obs, dict(fill_mass_g=float(keys[0]), speed_mm_s=float(keys[1]), water_ratio=float(col))


@pytest.mark.skipif(not PAPER.is_file(), reason=f"paper text not found at {PAPER} "
                    "(set RICEOMM_PAPER to its path to run this cross-check)")
def test_every_table_cell_matches_paper_text(paper):
    tables = parse_paper_tables(PAPER.read_text(encoding="utf-8"))
    assert sorted(tables) == [1, 2, 3, 4, 5, 6]
    for t, cells in tables.items():
        assert len(cells) == (paper["table"] == t).sum(), f"Table {t}"
        for keys, col, mean, sd, letters in cells:
            obs, cond = _cond(t, keys, col)
            r = one(paper, obs, table=t, **cond)
            where = f"Table {t} {keys} {col}"
            d = int(r["decimals"])
            assert f"{r['mean']:.{d}f}" == mean, where
            if sd is None:
                assert math.isnan(r["sd"]) and not r["sd_reported"], where
            else:
                assert f"{r['sd']:.{d}f}" == sd and r["sd_reported"], where
            assert r["significance_group"] == letters, where


@pytest.mark.skipif(not PAPER.is_file(), reason=f"paper text not found at {PAPER}")
def test_text_values_are_printed_in_paper(paper):
    text = PAPER.read_text(encoding="utf-8")
    for _, r in paper[paper["table"].isna()].iterrows():
        d = int(r["decimals"])
        assert f"{r['mean']:.{d}f}" in text, r["observable"]
        if r["sd_reported"]:
            assert f"{r['mean']:.{d}f} ± {r['sd']:.{d}f}" in text, r["observable"]


# --- malformed files -----------------------------------------------------------------------------

HEADER = ",".join(REQUIRED_COLUMNS)
GOOD = "rice_ball_void_fraction,,1.4,24,1,,0.31,0.02,3,1"


def write(tmp_path, *lines, name="mine.csv"):
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return p


def test_user_file_loads_and_combines(tmp_path, paper):
    user = load_measurements(write(tmp_path, HEADER, GOOD))
    assert user["dataset"].item().endswith("mine.csv") and user["sd_reported"].item()
    both = combine(paper, user)
    assert len(both) == len(paper) + 1
    assert len(select(both, "rice_ball_void_fraction", fill_mass_g=24, speed_mm_s=1,
                      water_ratio=1.4)) == 3
    assert len(load_all([write(tmp_path, HEADER, GOOD)])) == len(paper) + 1


@pytest.mark.parametrize("lines, row, column", [
    ([HEADER.replace(",sd,", ","), GOOD.replace(",0.02,", ",")], "header", "sd"),
    ([HEADER, GOOD, GOOD.replace("0.31", "abc")], "data row 2, line 3", "mean"),
    ([HEADER, GOOD.replace("0.02", "-0.02")], "data row 1, line 2", "sd"),
    ([HEADER, GOOD.replace(",3,", ",0,")], "data row 1, line 2", "n"),
    ([HEADER, GOOD, "", GOOD.replace("rice_ball_void_fraction", "void")], "data row 2, line 4",
     "observable"),
    ([HEADER, GOOD[:-1] + "%"], "data row 1, line 2", "unit"),
    ([HEADER, GOOD.replace(",1.4,", ",1.4x,")], "data row 1, line 2", "water_ratio"),
    ([HEADER, GOOD.replace(",0.31,", ",,")], "data row 1, line 2", "mean"),
    ([HEADER, GOOD + ",extra"], "data row 1, line 2", "unit"),
])
def test_malformed_file_names_file_row_and_column(tmp_path, lines, row, column):
    p = write(tmp_path, *lines)
    with pytest.raises(MeasurementFileError) as err:
        load_measurements(p)
    msg = str(err.value)
    assert str(p) in msg and row in msg and f"'{column}'" in msg, msg


def test_sd_reported_must_agree_with_sd(tmp_path):
    p = write(tmp_path, HEADER + ",sd_reported", GOOD + ",false")
    with pytest.raises(MeasurementFileError, match="sd_reported"):
        load_measurements(p)


def test_validate_dataframe_directly(paper):
    assert validate(paper).equals(paper)
    bad = paper.copy()
    bad.loc[3, "sd"] = -1.0
    with pytest.raises(MeasurementFileError, match=r"my data: data row 4, column 'sd'"):
        validate(bad, source="my data")


# --- CLI -----------------------------------------------------------------------------------------

def cli(argv):
    parser = argparse.ArgumentParser(prog="riceomm")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["measurements", *argv])
    assert args.func is run
    return run(args)


def test_cli_csv_round_trips(tmp_path, paper):
    out = tmp_path / "all.csv"
    assert cli(["--format", "csv", "--out", str(out)]) == 0
    pd.testing.assert_frame_equal(load_measurements(out), paper)


def test_cli_includes_user_file_and_filters(tmp_path, capsys):
    user = write(tmp_path, HEADER, GOOD)
    assert cli(["--format", "json", "--file", str(user), "--observable",
                "rice_ball_void_fraction"]) == 0
    recs = json.loads(capsys.readouterr().out)
    assert len(recs) == 25 + 9 + 1 and {r["observable"] for r in recs} == {"rice_ball_void_fraction"}
    assert recs[-1]["dataset"] == str(user)


def test_cli_table_prints_printed_precision(capsys):
    assert cli(["--observable", "rice_ball_void_fraction"]) == 0
    out = capsys.readouterr().out
    assert "0.250 ± 0.016" in out and "0.330 ± 0.021" in out


@pytest.mark.parametrize("argv", [["--observable", "nonsense"], ["--file", "/nonexistent/x.csv"]])
def test_cli_bad_input_exit_2(argv, capsys):
    assert cli(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_cli_malformed_file_exit_2(tmp_path, capsys):
    bad = write(tmp_path, HEADER, GOOD.replace("0.02", "-0.02"))
    assert cli(["--file", str(bad)]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and str(bad) in cap.err and "data row 1" in cap.err and "'sd'" in cap.err
    assert cap.err.count("\n") == 1
