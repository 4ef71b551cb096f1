"""``measurements`` subcommand: print or export the paper's measurements, plus the user's own files.

The main ``riceomm`` CLI calls :func:`register` on its subparsers; the subcommand's handler is
stored as ``args.func`` (:func:`run`), which returns the exit status (0 ok, 2 bad input).
Standalone: ``python -m riceomm.measurements.cli measurements --format csv``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import pandas as pd

from .dataset import OBSERVABLES, MeasurementFileError, load_all

FORMATS = ("table", "csv", "json")


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``measurements`` subcommand to an argparse subparsers object; returns its parser."""
    p = subparsers.add_parser(
        "measurements",
        help="list the paper's measurements (and your own measurement files)",
        description="Print or export the measurements of the rice-ball paper as a tidy table. "
                    "Values are in the 'unit' column; conditions in g, mm/s and mN as the column "
                    "names say. Your own CSV files in the same format can be added with --file.")
    p.add_argument("--format", choices=FORMATS, default="table",
                   help="table (human-readable, default), csv (loadable again) or json (records)")
    p.add_argument("--file", action="append", default=[], metavar="PATH",
                   help="a measurement CSV of your own, same columns as the paper's (repeatable)")
    p.add_argument("--no-paper", action="store_true",
                   help="leave out the paper's measurements (only the --file data)")
    p.add_argument("--observable", action="append", default=[], metavar="NAME",
                   help="keep only this observable (repeatable); known: " + ", ".join(OBSERVABLES))
    p.add_argument("--out", metavar="PATH", help="write to PATH instead of standard output")
    p.set_defaults(func=run)
    return p


def _fmt_num(x) -> str:
    return "" if x is None or x is pd.NA or (isinstance(x, float) and math.isnan(x)) else f"{x:g}"


def _fmt_value(row) -> str:
    """'mean ± sd' at the printed precision (``decimals``) when known."""
    d = row["decimals"]
    fmt = (lambda x: f"{x:.{int(d)}f}") if d is not pd.NA else (lambda x: f"{x:g}")
    text = fmt(row["mean"])
    return text if math.isnan(row["sd"]) else f"{text} ± {fmt(row['sd'])}"


def format_table(df: pd.DataFrame) -> str:
    """Human-readable text table of a validated measurement frame."""
    if df.empty:
        return "(no measurements)\n"
    view = pd.DataFrame({
        "observable": df["observable"],
        "table": [_fmt_num(t) for t in df["table"]],
        "water_ratio": [_fmt_num(x) for x in df["water_ratio"]],
        "fill_g": [_fmt_num(x) for x in df["fill_mass_g"]],
        "speed_mm/s": [_fmt_num(x) for x in df["speed_mm_s"]],
        "preload_mN": [_fmt_num(x) for x in df["preload_mN"]],
        "value": [_fmt_value(r) for _, r in df.iterrows()],
        "unit": df["unit"],
        "n": [_fmt_num(x) for x in df["n"]],
        "sig": df["significance_group"],
    })
    if df["dataset"].nunique() > 1:
        view["dataset"] = df["dataset"]
    return view.to_string(index=False) + "\n"


def render(df: pd.DataFrame, fmt: str) -> str:
    """The frame as text in ``fmt`` (one of FORMATS)."""
    if fmt == "csv":
        return df.to_csv(index=False, lineterminator="\n")
    if fmt == "json":
        records = json.loads(df.to_json(orient="records"))  # NaN / NA -> null
        return json.dumps(records, indent=2, ensure_ascii=False) + "\n"
    return format_table(df)


def run(args) -> int:
    """Handler of ``measurements``: 0 on success, 2 (one-line message on stderr) on bad input."""
    try:
        unknown = [o for o in args.observable if o not in OBSERVABLES]
        if unknown:
            raise MeasurementFileError(f"--observable: unknown observable {unknown[0]!r} "
                                       f"(known: {', '.join(OBSERVABLES)})")
        df = load_all(args.file, include_paper=not getattr(args, "no_paper", False))
        if args.observable:
            df = df[df["observable"].isin(args.observable)].reset_index(drop=True)
        text = render(df, args.format)
        if args.out:
            with open(args.out, "w", encoding="utf-8", newline="") as fh:
                fh.write(text)
        else:
            sys.stdout.write(text)
    except MeasurementFileError as exc:
        print(f"riceomm measurements: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        where = exc.filename if exc.filename is not None else ""
        print(f"riceomm measurements: error: {where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    return 0


def main(argv=None) -> int:
    """Standalone entry point (the package CLI owns ``riceomm``; this is for testing)."""
    parser = argparse.ArgumentParser(prog="riceomm")
    sub = parser.add_subparsers(dest="command", required=True)
    register(sub)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
