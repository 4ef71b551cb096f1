"""The paper's measurements as a tidy table, and a validated loader for files in the same format.

One row is one printed number (a mean, a single value, or one bound of a range) of one observable
under one set of conditions.  Columns (units are fixed by the column name or given by ``unit``):

``observable``          registered name, see :data:`OBSERVABLES`
``table``               number of the paper's table (1-6); empty for values from the text / user data
``water_ratio``         mass ratio of cooking water to polished rice (dimensionless)
``fill_mass_g``         cooked rice filled into the 40 mm x 20 mm mould, g
``speed_mm_s``          compression (moulding) speed of the rice ball, mm/s
``preload_mN``          precompression load of the grain adhesion test, mN
``strain``              (optional) engineering strain of a point of a compression curve, 1; required
                        for the curve observables (:data:`CURVE_OBSERVABLES`), empty elsewhere. Rows of
                        one curve observable that share all other conditions form one curve.
``specimen``            (optional) the specimen (rice ball, grain) a single value comes from: rows with
                        a specimen are raw values (``sd`` empty, ``n`` empty or 1); the comparison
                        takes mean, sd, n and, along a curve, the correlation between strains from
                        the specimens.
``mean``                the value, in ``unit``
``sd``                  standard deviation, in ``unit``; empty (NaN) when none is printed, never 0
``n``                   number of replicates; empty when the paper does not state it
``unit``                unit of ``mean`` and ``sd``; must equal the registered unit of the observable
``sd_reported``         False where no sd is printed (``sd`` is then NaN)
``statistic``           ``mean`` (mean of n), ``value`` (single number, statistic not stated),
                        ``range_low`` / ``range_high`` (bound of a printed range)
``decimals``            digits after the decimal point as printed (for ``mean`` and ``sd``)
``significance_group``  the paper's letters; same letter = not significantly different (p < 0.05),
                        comparable only within one table
``source``              table or section of the paper (free text for user files)
``note``                judgement calls and caveats
``dataset``             added by the loaders: ``paper`` or the path of the user's file

Empty condition cells mean "does not apply / not stated".
"""

from __future__ import annotations

import csv
import math
import os
from importlib import resources

import numpy as np
import pandas as pd

# name -> (unit, description)
OBSERVABLES: dict[str, tuple[str, str]] = {
    "grain_major_axis_longitudinal": ("mm", "cooked grain, major axis of the longitudinal section"),
    "grain_major_axis_transverse": ("mm", "cooked grain, major axis of the transverse section"),
    "grain_minor_axis_transverse": ("mm", "cooked grain, minor axis of the transverse section"),
    "grain_adhesion_force": ("N", "maximum tensile force pulling one grain off four (extension 1 mm/s)"),
    "grain_apparent_modulus": ("kPa", "apparent elastic modulus of one cooked grain (compression 1 mm/s)"),
    "rice_ball_void_fraction": ("1", "void fraction of the rice ball, 1 - V_grains / V_ball"),
    "rice_ball_coordination_number": ("1", "contacts per grain in the rice ball (X-ray CT)"),
    "polished_rice_moisture_content": ("% w/w", "moisture content of polished rice before cooking"),
    "cooked_rice_moisture_content": ("% w/w", "moisture content of cooked rice"),
    "rice_ball_stress": ("kPa", "compressive stress of a rice ball at a strain (texture analyser curve)"),
    "grain_compression_stress": ("kPa", "compressive stress of one cooked grain between plates at a strain"),
    "rice_ball_inflection_strain_low": ("1", "lower bound of the inflection-point strain of rice balls"),
    "rice_ball_inflection_strain_high": ("1", "upper bound of the inflection-point strain of rice balls"),
    "molding_stress_low": ("kPa", "lower bound of the stress during compression moulding"),
    "molding_stress_high": ("kPa", "upper bound of the stress during compression moulding"),
    "rice_ball_bulk_density_low": ("g/cm^3", "lowest bulk density of the moulded rice balls"),
    "rice_ball_bulk_density_high": ("g/cm^3", "highest bulk density of the moulded rice balls"),
    "chef_molding_speed_first_low": ("mm/s", "lower bound of a sushi chef's first-moulding speed"),
    "chef_molding_speed_first_high": ("mm/s", "upper bound of a sushi chef's first-moulding speed"),
    "chef_molding_speed_second_low": ("mm/s", "lower bound of a sushi chef's second-moulding speed"),
    "chef_molding_speed_second_high": ("mm/s", "upper bound of a sushi chef's second-moulding speed"),
}

REQUIRED_COLUMNS = ("observable", "table", "water_ratio", "fill_mass_g", "speed_mm_s",
                    "preload_mN", "mean", "sd", "n", "unit")
OPTIONAL_COLUMNS = ("strain", "specimen", "sd_reported", "statistic", "decimals", "significance_group", "source",
                    "note", "dataset")
CONDITION_COLUMNS = ("water_ratio", "fill_mass_g", "speed_mm_s", "preload_mN")
#: Observables measured as curves: each row is one point, at its ``strain``.
CURVE_OBSERVABLES = ("rice_ball_stress", "grain_compression_stress")
STATISTICS = ("mean", "value", "range_low", "range_high")
_TRUE = {"true", "1", "yes", "y", "t"}
_FALSE = {"false", "0", "no", "n", "f"}
PAPER_DATASET = "paper"


class MeasurementFileError(ValueError):
    """A measurement file or table is malformed; the message names file, row and column."""


def _where(source, i, lines, column):
    """Location text: data row i (1-based, header not counted) and, if known, the file line."""
    line = f", line {lines[i - 1]}" if lines is not None else ""
    return f"{source}: data row {i}{line}, column '{column}'"


def _missing(v) -> bool:
    if v is None or v is pd.NA:
        return True
    if isinstance(v, str):
        return v.strip() == ""
    return isinstance(v, float) and math.isnan(v)


def _number(v, where, integer=False):
    """Cell -> float (NaN when empty); raises on text, inf, or a non-integer count."""
    if _missing(v):
        return np.nan
    try:
        x = float(v.strip()) if isinstance(v, str) else float(v)
    except (TypeError, ValueError):
        raise MeasurementFileError(f"{where}: {v!r} is not a number") from None
    if not math.isfinite(x):
        raise MeasurementFileError(f"{where}: {v!r} is not a finite number")
    if integer and x != int(x):
        raise MeasurementFileError(f"{where}: {v!r} is not a whole number")
    return x


def _text(v) -> str:
    return "" if _missing(v) else str(v).strip()


def _check_row(r, where):
    """Value checks of one parsed row (dict of floats / str); raises MeasurementFileError."""
    obs = r["observable"]
    if obs == "":
        raise MeasurementFileError(f"{where('observable')}: empty observable")
    if obs not in OBSERVABLES:
        raise MeasurementFileError(f"{where('observable')}: unknown observable {obs!r} "
                                   f"(known: {', '.join(sorted(OBSERVABLES))})")
    unit = OBSERVABLES[obs][0]
    if r["unit"] != unit:
        raise MeasurementFileError(f"{where('unit')}: unit {r['unit']!r} disagrees with the "
                                   f"registered unit {unit!r} of {obs!r}")
    if math.isnan(r["mean"]):
        raise MeasurementFileError(f"{where('mean')}: empty mean")
    if r["sd"] < 0:
        raise MeasurementFileError(f"{where('sd')}: sd {r['sd']:g} < 0")
    if r["n"] < 1:
        raise MeasurementFileError(f"{where('n')}: n {r['n']:g} < 1")
    for c in CONDITION_COLUMNS:
        if r[c] < 0:
            raise MeasurementFileError(f"{where(c)}: negative condition {r[c]:g}")
    curve = obs in CURVE_OBSERVABLES
    if curve and math.isnan(r["strain"]):
        raise MeasurementFileError(f"{where('strain')}: {obs!r} is a curve: each row needs its strain")
    if not curve and not math.isnan(r["strain"]):
        raise MeasurementFileError(f"{where('strain')}: strain {r['strain']:g} given for {obs!r}, which is not a "
                                   f"curve (curves: {', '.join(CURVE_OBSERVABLES)})")
    if not (math.isnan(r["strain"]) or 0 <= r["strain"] < 1):
        raise MeasurementFileError(f"{where('strain')}: strain {r['strain']:g} outside [0, 1)")
    if r["specimen"]:
        if not math.isnan(r["sd"]):
            raise MeasurementFileError(f"{where('sd')}: a specimen's row is one value: sd must be empty "
                                       f"(the spread comes from the specimens)")
        if not (math.isnan(r["n"]) or r["n"] == 1):
            raise MeasurementFileError(f"{where('n')}: a specimen's row is one value: n {r['n']:g} must be empty or 1")
    if r["table"] < 1:
        raise MeasurementFileError(f"{where('table')}: table number {r['table']:g} < 1")
    if r["decimals"] < 0:
        raise MeasurementFileError(f"{where('decimals')}: decimals {r['decimals']:g} < 0")
    if r["statistic"] not in STATISTICS:
        raise MeasurementFileError(f"{where('statistic')}: {r['statistic']!r} is not one of "
                                   f"{', '.join(STATISTICS)}")


def _sd_reported(v, sd, where):
    """Parse/derive the sd_reported flag and check it against the sd cell."""
    if _missing(v):
        return not math.isnan(sd)
    s = str(v).strip().lower()
    if s not in _TRUE | _FALSE:
        raise MeasurementFileError(f"{where('sd_reported')}: {v!r} is not true/false")
    flag = s in _TRUE
    if flag == math.isnan(sd):
        state = "empty" if flag else "given"
        raise MeasurementFileError(f"{where('sd_reported')}: sd_reported is {flag} but sd is {state}")
    return flag


def validate(df: pd.DataFrame, source: str = "<dataframe>", lines=None) -> pd.DataFrame:
    """Check a measurement table and return it normalised (floats, nullable ints, bools, str).

    ``source`` names the table in messages; ``lines`` (optional) gives the file line of each row.
    Raises :class:`MeasurementFileError` naming source, data row (1-based), line and column.
    Extra columns are kept, after the known ones.
    """
    if not isinstance(df, pd.DataFrame):
        raise MeasurementFileError(f"{source}: expected a pandas DataFrame, got {type(df).__name__}")
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise MeasurementFileError(f"{source}: header (line 1), column '{missing[0]}': missing "
                                   f"required column(s) {', '.join(missing)}")
    dup = df.columns[df.columns.duplicated()]
    if len(dup):
        raise MeasurementFileError(f"{source}: header (line 1), column '{dup[0]}': duplicated column")
    if lines is not None and len(lines) != len(df):
        lines = None
    numeric = ("table", *CONDITION_COLUMNS, "strain", "mean", "sd", "n", "decimals")
    out = []
    for i, rec in enumerate(df.to_dict("records"), start=1):
        def where(col, _i=i):
            return _where(source, _i, lines, col)
        r = {c: _number(rec.get(c), where(c), integer=c in ("table", "n", "decimals"))
             for c in numeric}
        for c in ("observable", "unit", "specimen", "significance_group", "source", "note", "dataset"):
            r[c] = _text(rec.get(c))
        r["statistic"] = _text(rec.get("statistic")) or "mean"
        _check_row(r, where)
        r["sd_reported"] = _sd_reported(rec.get("sd_reported"), r["sd"], where)
        out.append(r)
    _check_duplicates(out, source, lines)
    known = [*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS]
    res = pd.DataFrame(out, columns=known)
    for c in ("table", "n", "decimals"):
        res[c] = pd.array([None if math.isnan(x) else int(x) for x in res[c]], dtype="Int64")
    for c in (*CONDITION_COLUMNS, "strain", "mean", "sd"):
        res[c] = res[c].astype(float)
    res["sd_reported"] = res["sd_reported"].astype(bool)
    for c in [c for c in df.columns if c not in known]:
        res[c] = df[c].to_numpy()
    return res


#: What identifies a measurement: two rows alike in all of these are one measurement given twice.
IDENTITY = ("observable", "table", *CONDITION_COLUMNS, "strain", "specimen", "statistic", "dataset")


def _check_duplicates(rows, source, lines) -> None:
    """A measurement given twice would be counted twice in every misfit: refuse it."""
    seen = {}
    for i, r in enumerate(rows, start=1):
        key = tuple("" if isinstance(r[c], float) and math.isnan(r[c]) else r[c] for c in IDENTITY)
        if key in seen:
            j = seen[key]
            where = _where(source, i, lines, "observable").rsplit(", column", 1)[0]
            raise MeasurementFileError(f"{where}: duplicate of data row {j} (the same observable {r['observable']!r}, "
                                       f"table and conditions); give each measurement once (mean, sd and n of "
                                       f"its replicates)")
        seen[key] = i


def _read_raw(path) -> tuple[pd.DataFrame, list[int]]:
    """Read a CSV as strings, skipping blank lines; returns the table and each row's file line."""
    name = os.fspath(path)
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            header, rows, lines = None, [], []
            for rec in reader:
                if not any(cell.strip() for cell in rec):
                    continue
                if header is None:
                    header = [h.strip() for h in rec]
                    continue
                if len(rec) != len(header):
                    short = len(rec) < len(header)
                    col = header[len(rec)] if short else header[-1]
                    what = "field missing" if short else "extra field(s) after this column"
                    raise MeasurementFileError(
                        f"{name}: data row {len(rows) + 1}, line {reader.line_num}, column "
                        f"'{col}': {what} ({len(rec)} fields, header has {len(header)})")
                rows.append(rec)
                lines.append(reader.line_num)
    except UnicodeDecodeError as exc:
        raise MeasurementFileError(f"{name}: not a UTF-8 text file ({exc.reason})") from None
    except csv.Error as exc:
        raise MeasurementFileError(f"{name}: line {reader.line_num}: malformed CSV ({exc})") from None
    if header is None:
        raise MeasurementFileError(f"{name}: empty file, no header line")
    return pd.DataFrame(rows, columns=header, dtype=object), lines


def load_measurements(path, dataset: str | None = None) -> pd.DataFrame:
    """Load and validate a user's measurement CSV (format of the packaged file).

    Fills ``dataset`` with ``dataset`` or the path where the file leaves it empty.
    Raises MeasurementFileError (malformed) or OSError (unreadable).
    """
    name = os.fspath(path)
    raw, lines = _read_raw(path)
    df = validate(raw, source=name, lines=lines)
    label = dataset if dataset is not None else name
    df["dataset"] = [d or label for d in df["dataset"]]
    return df


def paper_csv_path():
    """Traversable path of the packaged CSV of the paper's measurements."""
    return resources.files("riceomm.measurements").joinpath("data", "paper_measurements.csv")


def load_paper_measurements() -> pd.DataFrame:
    """The paper's measurements (validated), ``dataset`` = ``paper``."""
    with resources.as_file(paper_csv_path()) as p:
        return load_measurements(p, dataset=PAPER_DATASET)


def combine(*frames: pd.DataFrame) -> pd.DataFrame:
    """Stack validated measurement tables (e.g. paper + user files) into one, re-validated."""
    if not frames:
        return validate(pd.DataFrame(columns=list(REQUIRED_COLUMNS)))
    stacked = pd.concat([validate(f, source=f"combine() argument {k}") for k, f in
                         enumerate(frames, start=1)], ignore_index=True)
    return validate(stacked, source="combine()")


def load_all(paths=(), include_paper: bool = True) -> pd.DataFrame:
    """Paper measurements (unless ``include_paper`` is False) plus each user file in ``paths``."""
    frames = [load_paper_measurements()] if include_paper else []
    frames += [load_measurements(p) for p in paths]
    return combine(*frames)


def select(df: pd.DataFrame, observable: str | None = None, **conditions) -> pd.DataFrame:
    """Rows of ``observable`` whose condition columns equal ``conditions`` (e.g. water_ratio=1.4).

    Condition values compare with a tolerance of 1e-9; ``None`` matches an empty cell.
    """
    mask = np.ones(len(df), dtype=bool)
    if observable is not None:
        if observable not in OBSERVABLES:
            raise KeyError(f"unknown observable {observable!r}")
        mask &= (df["observable"] == observable).to_numpy()
    for col, val in conditions.items():
        if col not in df.columns:
            raise KeyError(f"no column {col!r}")
        x = df[col].to_numpy(dtype=float, na_value=np.nan)
        mask &= np.isnan(x) if val is None else np.isclose(x, float(val), rtol=0, atol=1e-9)
    return df[mask]


def get_range(df: pd.DataFrame, base: str) -> tuple[float, float]:
    """(low, high) of a range stored as rows ``<base>_low`` and ``<base>_high``, in their unit."""
    vals = []
    for end in ("low", "high"):
        rows = select(df, f"{base}_{end}")
        if len(rows) != 1:
            raise KeyError(f"expected one row of {base}_{end}, found {len(rows)}")
        vals.append(float(rows["mean"].iloc[0]))
    return vals[0], vals[1]
