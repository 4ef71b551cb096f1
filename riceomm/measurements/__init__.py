"""The paper's measurements (Tables 1-6 and values in the text) as a validated tidy table.

>>> from riceomm.measurements import load_paper_measurements, select
>>> df = load_paper_measurements()
>>> select(df, "rice_ball_void_fraction", table=3, fill_mass_g=24, speed_mm_s=1)["mean"].item()
0.33

Values are in the row's ``unit`` (see ``OBSERVABLES``); conditions in the units of their column
names (``fill_mass_g`` in g, ``speed_mm_s`` in mm/s, ``preload_mN`` in mN). Provenance and
judgement calls: ``data/README.md`` in this package.
"""

from .dataset import (
    CONDITION_COLUMNS,
    CURVE_OBSERVABLES,
    OBSERVABLES,
    OPTIONAL_COLUMNS,
    REQUIRED_COLUMNS,
    STATISTICS,
    MeasurementFileError,
    combine,
    get_range,
    load_all,
    load_measurements,
    load_paper_measurements,
    paper_csv_path,
    select,
    validate,
)

__all__ = [
    "CONDITION_COLUMNS", "CURVE_OBSERVABLES", "OBSERVABLES", "OPTIONAL_COLUMNS", "REQUIRED_COLUMNS", "STATISTICS",
    "MeasurementFileError", "combine", "get_range", "load_all", "load_measurements",
    "load_paper_measurements", "paper_csv_path", "select", "validate",
]
