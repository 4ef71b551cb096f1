"""The bad-input catalogue: every case ends with a clear message naming the file, field and value, a
non-zero exit status, no traceback, and no damage to results already on disk. Property-based tests
(hypothesis) fuzz the protocol-file and measurement-file parsers."""

from __future__ import annotations

import json
import sqlite3
import string
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from riceomm.cli import main
from riceomm.measurements import MeasurementFileError, load_measurements
from riceomm.protocols.sweep import Protocol, ProtocolError

PAPER_HEADER = ("observable,table,water_ratio,fill_mass_g,speed_mm_s,preload_mN,mean,sd,n,unit,sd_reported,"
                "statistic,decimals,significance_group,source,note")
GOOD_ROW = "grain_major_axis_longitudinal,1,1.2,,,,7.41,0.85,5,mm,true,mean,2,,mine,"

SYSTEM = "[grain]\nn_beads = 30\n[packing]\ngrid = [2, 2, 2]\nseed = 3\ncompress_time = 1.0\nrelax_time = 0.5\n"
RUN = ("[run]\nK = 100.0\nepsilon = 1.0\ncutoff = 2.5\nfree_volume = 0.30\ncompression_rate = 0.5\n"
       "total_steps = 400\noutput_interval = 100\nmax_strain = 0.5\nrelax_time = 0.1\n")


def protocol_text(tmp: Path, run=RUN, sweep="[sweep]\nepsilon = [1.0]\n", head=None) -> str:
    """A protocol of ``tmp/sys.toml`` (the test writes SYSTEM there unless a case gives its own)."""
    sysf = tmp / "sys.toml"
    head = f'name = "bad"\nsystem = "{sysf}"\n' if head is None else head
    return head + run + sweep


# Each case: (id, files {name: text or bytes}, argv with {tmp} for the folder, words the message must hold).
def cases(tmp: Path):
    P = lambda **kw: protocol_text(tmp, **kw)  # noqa: E731
    proto = ["protocol", "{tmp}/p.toml", "--out", "{tmp}/out", "--no-progress"]
    meas = ["measurements", "--no-paper", "--file", "{tmp}/m.csv"]
    return [
        # protocol files
        ("toml-syntax", {"p.toml": "name = \n[run"}, proto, ["p.toml", "line"]),
        ("empty-protocol", {"p.toml": ""}, proto, ["p.toml", "system"]),
        ("binary-protocol", {"p.toml": b"\x89PNG\x00\xff\xfe"}, proto, ["p.toml", "not a UTF-8 text file"]),
        ("no-system", {"p.toml": P(head='name = "bad"\n')}, proto, ["p.toml", "system"]),
        ("no-cutoff", {"p.toml": P(run=RUN.replace("cutoff = 2.5\n", ""))}, proto, ["p.toml", "cutoff"]),
        ("unknown-top-key", {"p.toml": "colour = 1\n" + P()}, proto, ["p.toml", "colour"]),
        ("unknown-table", {"p.toml": P() + "[sweep2]\nK = [1.0]\n"}, proto, ["p.toml", "sweep2"]),
        ("unknown-run-key", {"p.toml": P(run=RUN + "stifness = 3\n")}, proto, ["p.toml", "stifness"]),
        ("scalar-sweep", {"p.toml": P(sweep="[sweep]\nK = 100\n")}, proto, ["p.toml", "K = 100", "list"]),
        ("text-K", {"p.toml": P(run=RUN.replace("K = 100.0", 'K = "hard"'))}, proto, ["p.toml", "K", "hard"]),
        ("negative-K", {"p.toml": P(run=RUN.replace("K = 100.0", "K = -5.0"))}, proto, ["p.toml", "K", "-5"]),
        ("free-volume-range", {"p.toml": P(run=RUN.replace("0.30", "1.5"))}, proto, ["p.toml", "free_volume", "1.5"]),
        ("interval-longer-than-run", {"p.toml": P(run=RUN.replace("output_interval = 100", "output_interval = 900"))},
         proto, ["p.toml", "output_interval", "900"]),
        ("bad-mode", {"p.toml": P(sweep='[sweep]\nmode = "diagonal"\nK = [1.0]\n')}, proto, ["p.toml", "diagonal"]),
        ("unknown-effect", {"p.toml": P() + '[[effects]]\ntype = "Glitter"\n'}, proto, ["p.toml", "Glitter"]),
        ("effect-param-range", {"p.toml": P() + '[[effects]]\ntype = "SoftSurfaceLayer"\nA = -1.0\n'}, proto,
         ["p.toml", "SoftSurfaceLayer.A", "-1"]),
        ("effect-unknown-param", {"p.toml": P() + '[[effects]]\ntype = "SoftSurfaceLayer"\nthickness_mm = 1.0\n'},
         proto, ["p.toml", "thickness_mm"]),
        ("sweep-of-absent-effect", {"p.toml": P(sweep='[sweep]\n"CapillaryBridge.gamma" = [1.0]\n')}, proto,
         ["p.toml", "CapillaryBridge"]),
        ("missing-plugin", {"p.toml": 'plugins = ["nowhere.py"]\n' + P()}, proto, ["nowhere.py"]),
        ("plugin-syntax", {"p.toml": 'plugins = ["bad_plugin.py"]\n' + P(), "bad_plugin.py": "class (:\n"}, proto,
         ["bad_plugin.py"]),
        ("plugin-raises", {"p.toml": 'plugins = ["raising.py"]\n' + P(), "raising.py": "raise RuntimeError('no')\n"},
         proto, ["raising.py", "no"]),
        ("box-below-2-cutoff", {"p.toml": P(run=RUN.replace("cutoff = 2.5", "cutoff = 6.0"))}, proto,
         ["cutoff", "6"]),
        # system files
        ("system-unknown-key", {"p.toml": P(), "sys.toml": SYSTEM + "[grain2]\n"}, proto, ["sys.toml", "grain2"]),
        ("system-bad-grid", {"p.toml": P(), "sys.toml": SYSTEM.replace("[2, 2, 2]", "[2, 2]")}, proto,
         ["sys.toml", "grid", "2, 2)"]),
        ("system-grain-field", {"p.toml": P(), "sys.toml": SYSTEM.replace("n_beads = 30", "n_beads = 30\ncolour = 2")},
         proto, ["sys.toml", "colour"]),
        ("system-missing", {"p.toml": P(head='name = "bad"\nsystem = "atlantis"\n')}, proto, ["atlantis"]),
        # the command line
        ("threads-zero", {"p.toml": P()}, proto + ["--threads", "0"], ["threads", "0"]),
        ("threads-negative", {"p.toml": P()}, proto + ["--threads", "-1"], ["threads", "-1"]),
        ("out-is-a-file", {"p.toml": P(), "afile": "x"}, ["protocol", "{tmp}/p.toml", "--out", "{tmp}/afile"],
         ["afile", "is a file"]),
        ("out-unwritable", {"p.toml": P()}, ["protocol", "{tmp}/p.toml", "--out", "/proc/riceomm-out"],
         ["/proc/riceomm-out"]),
        ("only-no-equals", {"p.toml": P()}, proto + ["--only", "K100"], ["--only", "K100"]),
        ("effects-json-missing", {"p.toml": P()}, proto + ["--effects", "{tmp}/none.json"], ["none.json"]),
        ("effects-json-bad", {"p.toml": P(), "e.json": "[{"}, proto + ["--effects", "{tmp}/e.json"], ["e.json"]),
        ("effects-json-not-list", {"p.toml": P(), "e.json": '{"type": "PlasticCreep"}'},
         proto + ["--effects", "{tmp}/e.json"], ["e.json", "list"]),
        ("compare-seeds-zero", {}, ["compare", "--seeds", "0", "--out", "{tmp}/cmp"], ["--seeds", "0"]),
        ("compare-epsilon-negative", {}, ["compare", "--epsilon", "-1", "--targets", "modulus", "--out", "{tmp}/cmp"],
         ["epsilon", "-1"]),
        ("compare-unknown-target", {}, ["compare", "--targets", "nosuch", "--out", "{tmp}/cmp"], ["nosuch"]),
        ("effects-plugin-missing", {}, ["effects", "--plugin", "{tmp}/ghost.py"], ["ghost.py"]),
        # measurement files
        ("meas-missing-column", {"m.csv": "observable,mean\nx,1\n"}, meas, ["m.csv", "missing required column"]),
        ("meas-text-value", {"m.csv": PAPER_HEADER + "\n" + GOOD_ROW.replace("7.41", "seven") + "\n"}, meas,
         ["m.csv", "row 1", "mean", "seven"]),
        ("meas-unknown-observable", {"m.csv": PAPER_HEADER + "\n" + GOOD_ROW.replace("grain_major_axis_longitudinal",
                                                                                   "crunchiness") + "\n"}, meas,
         ["m.csv", "crunchiness"]),
        ("meas-duplicate-row", {"m.csv": PAPER_HEADER + "\n" + GOOD_ROW + "\n" + GOOD_ROW + "\n"}, meas,
         ["m.csv", "row 2", "duplicate", "row 1"]),
        ("meas-empty", {"m.csv": ""}, meas, ["m.csv", "empty"]),
        ("meas-binary", {"m.csv": b"\xff\xfe\x00\x01garbage"}, meas, ["m.csv", "UTF-8"]),
        ("meas-negative-sd", {"m.csv": PAPER_HEADER + "\n" + GOOD_ROW.replace("0.85", "-0.85") + "\n"}, meas,
         ["m.csv", "sd", "-0.85"]),
        # catalogs and sweeps
        ("catalog-garbage", {"sw/catalog.sqlite": b"this is not sqlite" * 100}, ["sweep", "status", "{tmp}/sw"],
         ["catalog.sqlite", "not a readable SQLite catalog"]),
        ("catalog-absent", {"sw/readme": "x"}, ["sweep", "status", "{tmp}/sw"], ["no sweep catalog"]),
        ("sweep-workers-zero", {"p.toml": P()}, ["sweep", "{tmp}/p.toml", "--out", "{tmp}/sw", "--workers", "0"],
         ["--workers", "0"]),
        ("sweep-status-nowhere", {}, ["sweep", "status", "{tmp}/nowhere"], ["nowhere"]),
    ]


CASE_IDS = [c[0] for c in cases(Path("/x"))]


@pytest.fixture
def no_simulation(monkeypatch):
    """A case must be refused before any run or calibration starts (they would take minutes)."""
    import riceomm.compare.evaluate as ev
    import riceomm.protocols.compression as comp

    def started(*_a, **_k):
        raise AssertionError("the bad input was not refused before a simulation started")

    monkeypatch.setattr(comp, "thermalized_simulation", started)
    monkeypatch.setattr(ev, "calibrate", started)


@pytest.mark.parametrize("case_id", CASE_IDS)
def test_bad_input_is_named_without_a_traceback(case_id, tmp_path, capsys, no_simulation):
    _, files, argv, words = next(c for c in cases(tmp_path) if c[0] == case_id)
    files = {"sys.toml": SYSTEM, **files}
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(text if isinstance(text, bytes) else text.encode())
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    code = main([a.replace("{tmp}", str(tmp_path)) for a in argv])
    err = capsys.readouterr().err
    assert code != 0, err
    assert "Traceback" not in err
    for w in words:
        assert w in err, f"{w!r} not in: {err}"
    for p, data in before.items():  # nothing that was there is damaged
        assert p.read_bytes() == data, p


# ---- property-based: the parsers raise their own errors (or succeed), never anything else -------

toml_values = st.recursive(st.one_of(st.integers(-10**6, 10**6), st.floats(allow_nan=True), st.text(max_size=8),
                                     st.booleans()),
                           lambda inner: st.lists(inner, max_size=4), max_leaves=8)
keys = st.sampled_from(["K", "epsilon", "cutoff", "free_volume", "compression_rate", "total_steps",
                        "output_interval", "seed", "packing_seed", "max_strain", "mode", "samples", "seeds",
                        "replicates", "zzz", "SoftSurfaceLayer.A"])


def _toml(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if v != v else ("inf" if v == float("inf") else "-inf" if v == float("-inf") else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    return "[" + ", ".join(_toml(x) for x in v) + "]"


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(run=st.dictionaries(keys, toml_values, max_size=5), sweep=st.dictionaries(keys, toml_values, max_size=3))
def test_protocol_parser_fuzz(tmp_path, run, sweep):
    base = {"K": 100.0, "epsilon": 1.0, "cutoff": 2.5, "total_steps": 400, "output_interval": 100}
    run = {**base, **run}  # most examples get past the required keys to the values
    text = protocol_text(tmp_path, run="[run]\n" + "".join(f'"{k}" = {_toml(v)}\n' for k, v in run.items()),
                         sweep="[sweep]\n" + "".join(f'"{k}" = {_toml(v)}\n' for k, v in sweep.items()))
    path = tmp_path / "fuzz.toml"
    path.write_text(text)
    (tmp_path / "sys.toml").write_text(SYSTEM)
    try:
        proto = Protocol(str(path), "full")
        from riceomm.engine import EngineSettings
        proto.configs(EngineSettings())
    except ValueError as exc:  # ProtocolError, DesignError, parameter errors: all ValueError, naming the file
        assert str(path) in str(exc), exc


cells = st.one_of(st.text(alphabet=string.printable, max_size=6), st.sampled_from(["", "1", "-1", "nan", "1e999"]))


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(rows=st.lists(st.lists(cells, min_size=16, max_size=16), min_size=1, max_size=3),
       mutate=st.integers(0, 15))
def test_measurement_parser_fuzz(tmp_path, rows, mutate):
    good = GOOD_ROW.split(",")
    lines = []
    for r in rows:
        row = list(good)
        row[mutate] = r[mutate].replace(",", ";").replace("\n", " ").replace("\r", " ").replace('"', "'")
        lines.append(",".join(row))
    path = tmp_path / "fuzz.csv"
    path.write_text(PAPER_HEADER + "\n" + "\n".join(lines) + "\n")
    try:
        df = load_measurements(path)
        assert len(df) == len(rows)
    except MeasurementFileError as exc:
        assert str(path) in str(exc)
