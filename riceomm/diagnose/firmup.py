r"""Firming up a ranking that is not firm: more seeds for the candidates that compete for first place.

Where resampling the seeds (:mod:`riceomm.diagnose.stability`) puts another candidate first in at
least :data:`MIN_SHARE` of the resamples, or its LM within :data:`OVERLAP_SD` resampling sds of the
first's (:func:`contenders`), the base model and those contenders are simulated at more
seeds (the same new seeds for every model: common random numbers), and the contenders' LMs, implied
strengths and shares of first place are recomputed on all the seeds, the base's noise model
re-estimated from them. The other candidates keep their first-round scores: the seeds put them first
in fewer than :data:`MIN_SHARE` of the resamples. The ranking's corrected p-values stay those of the
first round (the null is simulated on its seeds for every candidate alike); the firm-up decides the
order among the contenders, and the lead it names (:func:`leading`) carries its firm-up scores into
the refit and the verdict, with the contenders' smallest corrected p: they compete for one misfit, and
three seeds may give the true one a wrong sign (LM 0, p 1) where another is significant.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .score import candidate_scores
from .stability import OVERLAP_SD, ranking_stability, rivals

#: A candidate first in at least this share of the resamples competes for first place, and so does one
#: whose LM lies within :data:`~riceomm.diagnose.stability.OVERLAP_SD` resampling sds of the first's.
MIN_SHARE = 0.05
#: Columns the firm-up adds to the ranking (suffixed copies of the first round's).
COLUMNS = ("LM", "strength_hat", "strength_sd", "LM_sd_seeds", "share_ranked_first", "chi2_before",
           "chi2_after_predicted")
#: The columns :func:`leading` takes from the firm-up.
LEAD_COLUMNS = ("LM", "strength_hat", "strength_sd", "chi2_before", "chi2_after_predicted")
SUFFIX = "_firm_up"


def contenders(ranking: pd.DataFrame, min_share: float = MIN_SHARE, overlap_sd: float = OVERLAP_SD) -> list[str]:
    """The candidates that compete for first place: the first and every other with a positive LM that
    the seeds' resampling puts first in at least ``min_share`` of the resamples, or whose LM lies within
    ``overlap_sd`` resampling sds (``LM_sd_seeds``) of the first's, the two sds added; [] where there
    is none (or the resampling is unknown, e.g. with one seed). The second rule because the resampling
    of three seeds knows only their spread: on the paper's data with the mouldings it put
    LoadHistoryAdhesion first in 100 % of the resamples (LM 344 +- 152) on one CPU kind's trajectories
    and ContactDamping ahead of it on another's."""
    if len(ranking) < 2 or "share_ranked_first" not in ranking:
        return []
    r = ranking.sort_values("LM", ascending=False)
    shared, close, _ = rivals(r, min_share, overlap_sd)
    keep = set(shared.index[shared["LM"] > 0]) | set(close.index)
    return [] if not keep else [str(r["candidate"].iloc[0]), *(str(c) for i, c in r["candidate"].iloc[1:].items()
                                                                if i in keep)]


def more_seeds(seeds, n: int, limit: int | None = None) -> list[int]:
    """``n`` seeds after the largest of ``seeds`` (ints); ``limit``: the first seed they must stay below
    (the truth's, in a synthetic data set)."""
    if n < 1:
        raise ValueError(f"firm-up seeds: n={n} must be >= 1")
    start = max(int(s) for s in seeds) + 1
    out = list(range(start, start + n))
    if limit is not None and out[-1] >= limit:
        raise ValueError(f"firm-up seeds {out[0]}..{out[-1]} reach {limit}, the first seed reserved for the truth")
    return out


def firm_up_scores(base, moved: dict, step: float) -> pd.DataFrame:
    """The contenders' scores on more seeds. ``base``: the base model's evaluation on all the seeds
    (``residuals``, ``simulated``, ``noise``), ``moved``: {name: that candidate's evaluation on the same
    seeds}; ``step``: the candidates' strength [1]. One row per candidate, sorted by LM: candidate and
    the :data:`COLUMNS` with :data:`SUFFIX`."""
    names = list(moved)
    ranking = candidate_scores(base.residuals, {n: e.residuals for n, e in moved.items()}, {n: step for n in names},
                               base.noise)
    stab = ranking_stability(base.residuals, base.simulated, {n: e.simulated for n, e in moved.items()}, step,
                             base.noise)
    table = ranking.merge(stab, on="candidate", how="left")[["candidate", *COLUMNS]]
    return table.rename(columns={c: c + SUFFIX for c in COLUMNS}).sort_values("LM" + SUFFIX, ascending=False,
                                                                               ignore_index=True)


def reorder(ranking: pd.DataFrame, firm: pd.DataFrame) -> pd.DataFrame:
    """The ranking with the firm-up's columns, its contenders first in the firm-up's order, then the
    other candidates in the first round's (NaN in the firm-up columns)."""
    merged = ranking.merge(firm, on="candidate", how="left")
    top = merged[merged["candidate"].isin(firm["candidate"])].sort_values("LM" + SUFFIX, ascending=False)
    rest = merged[~merged["candidate"].isin(firm["candidate"])].sort_values("LM", ascending=False)
    return pd.concat([top, rest], ignore_index=True)


def _firmed(row) -> bool:
    v = row.get("LM" + SUFFIX, np.nan)
    return v is not None and bool(np.isfinite(float(v)))


def leading(ranking: pd.DataFrame) -> pd.Series:
    """The ranking's first row as the refit and the verdict read it: after a firm-up, its LM, strength,
    sd and predicted chi^2 are the firm-up's (``strength_sd_linearised`` too: no simulated-null
    inflation), its ``p_value_corrected`` the contenders' smallest; otherwise the row as it is."""
    best = ranking.iloc[0].copy()
    if not _firmed(best):
        return best
    for c in LEAD_COLUMNS:
        best[c] = best[c + SUFFIX]
    best["strength_sd_linearised"] = best["strength_sd"]
    best["p_value_corrected"] = float(ranking[ranking["LM" + SUFFIX].notna()]["p_value_corrected"].min())
    return best


def comparable_lm(row) -> float:
    """The LM to compare candidates by: the firm-up's where it ran for this one, else the first round's."""
    return float(row["LM" + SUFFIX]) if _firmed(row) else float(row["LM"])


def firm_up_note(ranking: pd.DataFrame, seeds_all, n_first: int, min_share: float = MIN_SHARE) -> str:
    """The verdict's clause on the firm-up (``ranking`` as :func:`reorder` returns it; ``seeds_all``:
    the seeds of the firm-up; ``n_first``: the first round's number of seeds): which contenders were
    simulated at how many seeds, the first's share, and whether the order is firm now."""
    col = "share_ranked_first" + SUFFIX
    if col not in ranking:
        return ""
    top = ranking[ranking[col].notna()]
    if top.empty:
        return ""
    best, others = top.iloc[0], top.iloc[1:]
    close = others[others[col] >= min_share]
    head = (f"; firmed up with {len(seeds_all) - n_first} more seeds ({len(seeds_all)} in all) for "
            f"{', '.join(top['candidate'])}: {best['candidate']} first in {100 * best[col]:.0f} % of the resamples")
    if close.empty:
        return head + ", a firm order"
    return (head + ", " + ", ".join(f"{r['candidate']} {100 * r[col]:.0f} %" for _, r in close.iterrows())
            + ": still not firm (more seeds would tell them apart)")
