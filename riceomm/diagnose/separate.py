"""Which test would tell apart candidates that the data cannot: each candidate, at the strength that
fits the data, simulated on probe conditions the data lack; the probes ranked by how many standard
errors (a measurement as precise as the data's own, else the paper's, plus the simulations'
replicate noise) the predictions differ."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..compare.core import condition_key, range_observable

#: Targets whose virtual tests can probe a condition the data lack (the curves need measured strains).
PROBE_TARGETS = ("modulus", "ball", "adhesion", "molding")
#: Those probed by default: the moulding's 15 quick runs cost about 5 min per model on 2 cores, more
#: than the other three together (benchmarks/README.md), so it is probed only when asked.
DEFAULT_PROBE_TARGETS = ("modulus", "ball", "adhesion")
#: Preloads [mN] probed beyond the paper's 40-120 mN (a pull-off after a lighter and a heavier press).
EXTRA_PRELOADS_MN = (20.0, 200.0)
#: Slowest moulding probed at full scale [mm/s] (0.1 mm/s is 10^6 steps of 27 grains per run).
PROBE_MIN_SPEED_MM_S = 1.0
#: A probe separates two candidates when their predictions differ by at least this many standard errors.
SEPARATES_SE = 2.0


def probe_measurements(paper: pd.DataFrame, data: pd.DataFrame, observables) -> pd.DataFrame:
    """Rows of the measurement-table format at the conditions a test could add: the paper's rows of
    ``observables`` plus the pull-off after :data:`EXTRA_PRELOADS_MN` (mean and relative sd of the
    nearest measured preload), less every condition already in ``data``. Where ``data`` measure an
    observable, its probes take the data's median relative sd and n (a test like the user's own);
    else the paper's. The means only carry that noise (sd / mean); nothing is scored against them."""
    p = paper[paper["observable"].isin(observables)].copy()
    adh = p[p["observable"] == "grain_adhesion_force"]
    extra = []
    for wr, g in adh.groupby("water_ratio"):
        for load in EXTRA_PRELOADS_MN:
            if not np.isclose(g["preload_mN"], load).any():
                near = g.iloc[int(np.argmin(np.abs(g["preload_mN"].to_numpy(float) - load)))].copy()
                near["preload_mN"] = load
                near["source"] = f"probe: preload beyond the paper's (mean and sd of its {load:g} mN neighbour's)"
                extra.append(near)
    if extra:
        p = pd.concat([p, pd.DataFrame(extra)], ignore_index=True)
    have = set(condition_key(data, observable=True)) if len(data) else set()
    p = p[~condition_key(p, observable=True).isin(have)].reset_index(drop=True)
    # the noise of a test like the data's own where they measure the observable: their median
    # relative sd and replicate count, carried by sd / mean (separation() scales it to the prediction)
    if len(data) and "sd" in data:
        for obs, d in data.groupby(range_observable(data["observable"].astype(str))):
            rel = (pd.to_numeric(d["sd"], errors="coerce") / pd.to_numeric(d["mean"], errors="coerce").abs())
            rel = rel.replace([np.inf, -np.inf], np.nan).dropna()
            rows = range_observable(p["observable"].astype(str)) == obs
            if not len(rel) or not rows.any():
                continue
            p.loc[rows, "sd"] = float(rel.median()) * p.loc[rows, "mean"].astype(float).abs()
            n = pd.to_numeric(d["n"], errors="coerce").dropna() if "n" in d else pd.Series(dtype=float)
            if len(n):
                p.loc[rows, "n"] = int(n.median())
            p.loc[rows, "source"] = "probe: the noise of the data's own rows of this observable"
    if "dataset" in p:
        p["dataset"] = "probe"
    return p


def separation(residuals: dict, names: list[str], top: int = 5) -> pd.DataFrame:
    """Probe rows ranked by how far the candidates' predictions lie apart.

    residuals : ``{candidate: residual table}`` of each candidate's model on the probes (columns
        ``row, observable, condition, unit, simulated, sim_sd, n_sim, sd, n, role``).
    names : the best candidate first, then the ones it is not told apart from.
    Returns one row per probe condition and pair (the best against each other): ``predicted_a``,
    ``predicted_b`` [row unit], ``difference`` (b - a), ``measurement_sd`` (the probe's relative sd,
    sd / measured, times the mean of the two predictions' magnitudes: a test of the same precision
    on these values; the absolute sd where measured is 0), ``se`` (sqrt(measurement_sd^2/n +
    sim_sd_a^2/n_sim_a + sim_sd_b^2/n_sim_b)) and ``separation_se`` = |difference| / se, largest
    first; ``top`` rows per pair.
    """
    best = residuals[names[0]]
    best = best[best["role"] == "test"].set_index("row")
    out = []
    for other in names[1:]:
        o = residuals[other]
        o = o[o["role"] == "test"].set_index("row")
        rows = best.index.intersection(o.index)
        a, b = best.loc[rows], o.loc[rows]
        sd, measured = a["sd"].astype(float), a["measured"].astype(float)
        rel = (sd / measured.abs()).where(measured != 0)
        scale = (a["simulated"].abs() + b["simulated"].abs()) / 2
        meas_sd = (rel * scale).where(rel.notna(), sd)
        meas_var = (meas_sd ** 2 / a["n"].astype(float).clip(lower=1)).fillna(0.0)
        se = np.sqrt(meas_var + a["sim_sd"] ** 2 / a["n_sim"] + b["sim_sd"] ** 2 / b["n_sim"])
        d = b["simulated"] - a["simulated"]
        t = pd.DataFrame({"candidate_a": names[0], "candidate_b": other, "observable": a["observable"],
                          "condition": a["condition"], "unit": a["unit"], "predicted_a": a["simulated"],
                          "predicted_b": b["simulated"], "difference": d, "measurement_sd": meas_sd, "se": se,
                          "separation_se": (d.abs() / se).where(se > 0, np.inf * (d.abs() > 0))})
        out.append(t.sort_values("separation_se", ascending=False).head(top))
    if not out:
        return pd.DataFrame(columns=["candidate_a", "candidate_b", "observable", "condition", "unit", "predicted_a",
                                     "predicted_b", "difference", "measurement_sd", "se", "separation_se"])
    return pd.concat(out, ignore_index=True).reset_index(drop=True)


def describe(table: pd.DataFrame) -> str:
    """The verdict's clause: per pair, the probe that separates it best, or that none does."""
    if table is None or not len(table):
        return ""
    parts = []
    for other, g in table.groupby("candidate_b", sort=False):
        r = g.iloc[0]
        if r["separation_se"] >= SEPARATES_SE:
            parts.append(f"{r['observable']} at {r['condition']} would separate {r['candidate_a']} from {other} "
                         f"({r['predicted_a']:.3g} vs {r['predicted_b']:.3g} {r['unit']}, "
                         f"{r['separation_se']:.1f} se apart)")
        else:
            parts.append(f"no virtual test tried separates {r['candidate_a']} from {other} by {SEPARATES_SE:g} se "
                         f"(best: {r['observable']} at {r['condition']}, {r['separation_se']:.1f} se)")
    return "; " + "; ".join(parts) + " (separating_tests.csv)"
