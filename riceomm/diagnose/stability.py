r"""How firmly the simulations rank the candidates: the score test's LM under a resampling of the seeds.

The ranking (:func:`riceomm.diagnose.score.candidate_scores`) reads each candidate's sensitivity
:math:`J_k` from a few replicate seeds shared with the base model (common random numbers). Where the
runs are chaotic (a moulding), the difference of two runs at one seed keeps much of their noise, so
the LM of a candidate moves with the seeds drawn, and two candidates whose LMs differ by far more than
the ranking's told-apart margin may still swap places. This module puts a number on it: a bootstrap
of the replicate seeds, one draw of seed labels with replacement per resample applied to every model
alike (the pairing kept), the simulated means recomputed from the drawn replicates, the base's noise
model kept (the residual variances and whitening of the ranking), and the LM of every candidate
recomputed as the ranking computes it. Replicates are drawn by their rank among a row's seed labels
(the d-th seed of every row), so a row of one run (a deterministic test) keeps it.

Per candidate: ``LM_sd_seeds`` (the bootstrap sd of its LM, dimensionless) and ``share_ranked_first``
(the fraction of resamples in which it has the largest LM, [0, 1]). With n seeds the bootstrap knows
only the n seeds' spread (it understates the sd by about sqrt((n-1)/n)); the point is an order of
magnitude, read beside the LM gaps.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..compare.core import condition_key
from .score import _rows

#: Resamples of the seeds.
DRAWS = 400


def _per_seed(sim: pd.DataFrame) -> dict:
    """{(observable, condition key): {seed: value}} of a simulated replicate table (one row per seed)."""
    keys = condition_key(sim)
    out: dict = {}
    for obs, k, seed, v in zip(sim["observable"], keys, sim["seed"] if "seed" in sim else [0] * len(sim),
                               sim["value"]):
        out.setdefault((obs, k), {})[seed] = float(v)
    return out


def _means(values: dict, rows: list, draw: np.ndarray, labels: list) -> np.ndarray:
    """Per row, the mean of the model's replicates at the drawn replicates: draw d is the row's d-th
    seed label (``labels``: per row, the base's sorted labels there; a row of one run, e.g. a
    deterministic test, always takes that one). A drawn label the model lacks there (a dropped
    replicate) is skipped; where it lacks them all, all its replicates there are averaged."""
    out = np.full(len(rows), np.nan)
    for i, key in enumerate(rows):
        v = values.get(key)
        if not v:
            continue
        own = labels[i]
        got = [v[own[d % len(own)]] for d in draw if own and own[d % len(own)] in v]
        out[i] = np.mean(got) if got else np.mean(list(v.values()))
    return out


def row_labels(base_values: dict, rows: list) -> list:
    """Per row, the base's seed labels there, sorted."""
    return [sorted(base_values.get(k, {}), key=str) for k in rows]


def ranking_stability(base_res: pd.DataFrame, base_sim: pd.DataFrame, moved_sim: dict, step: float, noise,
                      draws: int = DRAWS, seed: int = 0) -> pd.DataFrame:
    """One row per candidate of ``moved_sim`` ({name: its simulated replicate table}): ``LM_sd_seeds``
    and ``share_ranked_first`` (see the module). ``base_res``: the base's residual table (the rows
    scored, their ``measured`` values); ``base_sim``: its replicates; ``step``: the candidates'
    strength [1]; ``noise``: the base's noise model. Seeded (``seed``): the same tables give the same
    numbers."""
    b = _rows(base_res)
    rows = list(zip(b["observable"], condition_key(b)))
    measured = b["measured"].to_numpy(float)
    keys = list(b["row"])
    base_v = _per_seed(base_sim)
    labels = row_labels(base_v, rows)
    n_rep = max((len(x) for x in labels), default=0)  # replicates of the best-sampled row
    names = list(moved_sim)
    if not names or n_rep < 2:
        return pd.DataFrame({"candidate": names, "LM_sd_seeds": np.nan, "share_ranked_first": np.nan})
    moved_v = {n: _per_seed(moved_sim[n]) for n in names}
    rng = np.random.default_rng(seed)
    lm = np.zeros((draws, len(names)))
    for t in range(draws):
        draw = rng.integers(0, n_rep, n_rep)
        r = np.asarray(noise.whiten(keys, _means(base_v, rows, draw, labels) - measured), float)
        for c, n in enumerate(names):
            j = (np.asarray(noise.whiten(keys, _means(moved_v[n], rows, draw, labels) - measured), float) - r) / step
            ok = np.isfinite(j) & np.isfinite(r)
            g, h = float(np.sum(j[ok] * r[ok])), float(np.sum(j[ok] ** 2))
            lm[t, c] = g * g / h if h > 0 and g < 0 else 0.0
    best = lm.max(axis=1, keepdims=True)
    first = (lm == best) & (best > 0)
    share = first.sum(axis=0) / max(1, draws)
    return pd.DataFrame({"candidate": names, "LM_sd_seeds": lm.std(axis=0, ddof=1), "share_ranked_first": share})


#: A candidate whose LM lies within this many resampling sds of the first's (both sds added) is not
#: told apart from it by the seeds, whatever its share of first places.
OVERLAP_SD = 2.0


def rivals(ranking: pd.DataFrame, min_share: float = 0.05, overlap_sd: float = OVERLAP_SD):
    """The candidates after the ranking's first row that the seeds do not tell apart from it:
    (``shared``, ``close``, ``sd``). ``shared``: the rows first in at least ``min_share`` of the
    resamples; ``close``: the others with a positive LM within ``overlap_sd`` resampling sds of the
    first's (``LM_sd_seeds``, the two added; a missing sd counts as 0); ``sd``: those sds per row. Both
    empty where the resampling's shares are unknown (one seed)."""
    sd = ranking["LM_sd_seeds"].fillna(0.0) if "LM_sd_seeds" in ranking else pd.Series(0.0, index=ranking.index)
    others = ranking.iloc[1:]
    if "share_ranked_first" not in ranking or not np.isfinite(ranking["share_ranked_first"].to_numpy(float)).any():
        return others.iloc[:0], others.iloc[:0], sd
    best = ranking.iloc[0]
    first = others["share_ranked_first"] >= min_share
    near = (others["LM"] > 0) & (others["LM"] + overlap_sd * sd.iloc[1:] >= best["LM"] - overlap_sd * sd.iloc[0])
    return others[first], others[near & ~first], sd


def stability_note(ranking: pd.DataFrame, min_share: float = 0.05, overlap_sd: float = OVERLAP_SD) -> str:
    """The verdict's clause where the seeds' resampling puts another candidate first in at least
    ``min_share`` of the resamples, or leaves its LM (positive) within ``overlap_sd`` resampling sds of
    the first's (:func:`rivals`): those candidates and their shares or LMs (empty otherwise)."""
    if "share_ranked_first" not in ranking or len(ranking) < 2:
        return ""
    best = ranking.iloc[0]
    shared, close, sd = rivals(ranking, min_share, overlap_sd)
    if shared.empty and close.empty:
        return ""
    parts = [f"{r['candidate']} {100 * r['share_ranked_first']:.0f} %" for _, r in shared.iterrows()]
    text = (f"; the ranking is not firm: resampling the seeds puts {best['candidate']} first in "
            f"{100 * best['share_ranked_first']:.0f} % of the resamples" + (", " + ", ".join(parts) if parts else ""))
    if not close.empty:
        text += (f"; within {overlap_sd:g} resampling sds of its LM ({best['LM']:.3g} +- {sd.iloc[0]:.2g}): "
                 + ", ".join(f"{r['candidate']} ({r['LM']:.3g} +- {sd.loc[i]:.2g})" for i, r in close.iterrows()))
    return text + " (more seeds would tell them apart)"
