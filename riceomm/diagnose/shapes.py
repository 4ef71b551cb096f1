"""Misfit shapes: the directions a missing effect takes whatever it is, tested like candidates.

A missing effect outside the candidate list still leaves a pattern a scientist reads: one observable
off by a constant fraction, or off by a fraction that changes along one controlled variable (water
ratio, fill mass, speed, preload, strain). Each such pattern is a direction in the rows' space, the
raw vector ``v`` [row unit] that moves the model's simulated means by ``s`` x 100 % (offset) or by
``s`` x 100 % per span of the variable (trend, centred on the rows' mean of it):

* ``offset of O``: v_k = ybar_k on the rows of observable O, 0 elsewhere;
* ``trend of O along c``: v_k = ybar_k (x_k - mean x) / (max x - min x) on O's rows where c is known.

Each is scored as a candidate is (:mod:`riceomm.diagnose.score`: whitened score g, information H),
but two-sided (LM = g^2 / H: an effect may push either way), and the largest LM over all shapes is
referred to its own simulated null (the max-statistic over the same shapes in every null draw,
:func:`riceomm.diagnose.why.max_score_null`), so the test is corrected for the number of shapes and
for noise estimated from few replicates. The diagnosis' alarm uses it beside the omnibus chi^2 and
the best candidate (their smallest p, calibrated on the same null draws: :func:`riceomm.diagnose.why.min_p_null`). These tests are the general ones: no shape knows
an effect.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..compare.core import CONDITION_COLUMNS
from .score import sensitivity_rows
from .why import UNITS, scored_rows

#: Prefix of the shapes' names among the null's vectors (candidates have none).
PREFIX = "shape: "


def misfit_shapes(residuals: pd.DataFrame) -> dict[str, dict]:
    """{name: {"observable", "variable" ("" for an offset), "vector" (rows,) [row unit]}} over the
    scored rows of ``residuals`` (their order: :func:`riceomm.diagnose.why.scored_rows`). A trend
    needs at least three distinct values of its variable on the observable's rows."""
    r = scored_rows(residuals).reset_index(drop=True)
    y = r["simulated"].to_numpy(float)
    out = {}
    for obs in pd.unique(r["observable"]):
        on = (r["observable"] == obs).to_numpy()
        out[f"offset of {obs}"] = {"observable": obs, "variable": "", "vector": np.where(on, y, 0.0)}
        for c in CONDITION_COLUMNS:
            if c not in r:
                continue
            x = pd.to_numeric(r[c], errors="coerce").to_numpy(float)
            known = on & np.isfinite(x)
            if len(np.unique(x[known])) < 3:
                continue
            span = x[known].max() - x[known].min()
            u = np.where(known, (x - x[known].mean()) / span, 0.0)
            out[f"trend of {obs} along {c}"] = {"observable": obs, "variable": c, "vector": np.where(known, y * u, 0.0)}
    return out


def shape_scores(residuals: pd.DataFrame, shapes: dict, noise=None) -> pd.DataFrame:
    """One row per shape: score g, information H, two-sided LM = g^2/H, the size s = -g/H the data ask
    for (a fraction: +0.1 means the measurements lie 10 % above the model there, or 10 % more per span
    of the variable) and its sd 1/sqrt(H); sorted by LM. ``noise``: the comparison's noise model."""
    r = scored_rows(residuals).reset_index(drop=True)
    rows = []
    for name, s in shapes.items():
        moved = r.assign(simulated=r["simulated"].to_numpy(float) + s["vector"])
        j = sensitivity_rows(residuals, moved, 1.0, noise)
        g, h = float((j["J"] * j["r"]).sum()), float((j["J"] ** 2).sum())
        rows.append({"shape": name, "observable": s["observable"], "variable": s["variable"],
                     "unit_of_variable": UNITS.get(s["variable"], ""), "score": g, "information": h,
                     "LM": g * g / h if h > 0 else 0.0, "size": -g / h if h > 0 else 0.0,
                     "size_sd": float(1 / np.sqrt(h)) if h > 0 else float("inf"),
                     "n_rows": int(np.count_nonzero(s["vector"]))})  # the rows the shape moves
    cols = ["shape", "observable", "variable", "unit_of_variable", "score", "information", "LM", "size", "size_sd",
            "n_rows"]
    return pd.DataFrame(rows, columns=cols).sort_values("LM", ascending=False, ignore_index=True)


def describe(row) -> str:
    """A shape's finding in words: where the measurements lie from the model, by how much."""
    pct, sd = 100 * float(row["size"]), 100 * float(row["size_sd"])
    if not row["variable"]:
        return f"{row['observable']} measured {pct:+.0f} +- {sd:.0f} % from the model at every condition"
    return (f"{row['observable']} off the model by a fraction that changes {pct:+.0f} +- {sd:.0f} % over the "
            f"span of {row['variable']} [{row['unit_of_variable']}]")
