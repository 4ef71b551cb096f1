"""How firm a finished diagnosis' ranking is, recomputed from its folder's files.

    python benchmarks/ranking_stability.py DIAGNOSE_DIR [--draws 400] [--json OUT.json]

Reads ``base/residuals.csv``, ``base/simulated.csv`` and every ``candidate-*/simulated.csv`` of a
``python -m riceomm diagnose`` folder and prints, per candidate, its LM on all seeds, the spread of
its LM over resamples of the seeds and the share of resamples in which it is first
(:func:`riceomm.diagnose.stability.ranking_stability`, as the diagnosis computes them now), then its
LM on each single replicate (the d-th seed of every row) with the base residuals of all seeds fixed (how much of a sensitivity is the
seeds' noise). The noise model is the rows' own variances (r / se): a folder whose residuals hold a
curve (whitened with its covariance) is refused. The candidates' step is read from ``diagnosis.json``
(default 1).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from riceomm.compare.core import condition_key, residual_variance
from riceomm.compare.noise import NoiseModel
from riceomm.diagnose.score import _rows
from riceomm.diagnose.stability import DRAWS, _means, _per_seed, ranking_stability, row_labels

NAME = "ranking_stability.py"


def one_seed_lms(base_res, base_sim, moved_sim, step, noise) -> dict:
    """{candidate: {seed: LM}} with the sensitivity from one seed and the base residuals of all seeds."""
    b = _rows(base_res)
    rows, keys = list(zip(b["observable"], condition_key(b))), list(b["row"])
    measured = b["measured"].to_numpy(float)
    bv = _per_seed(base_sim)
    labels = row_labels(bv, rows)
    n_rep = max((len(x) for x in labels), default=0)
    r = np.asarray(noise.whiten(keys, _means(bv, rows, np.arange(n_rep), labels) - measured), float)
    out = {}
    for name, sim in moved_sim.items():
        mv, out[name] = _per_seed(sim), {}
        for i in range(n_rep):
            one = np.array([i])
            j = (np.asarray(noise.whiten(keys, _means(mv, rows, one, labels) - measured), float)
                 - np.asarray(noise.whiten(keys, _means(bv, rows, one, labels) - measured), float)) / step
            ok = np.isfinite(j) & np.isfinite(r)
            g, h = float(np.sum(j[ok] * r[ok])), float(np.sum(j[ok] ** 2))
            out[name][f"replicate {i + 1}"] = g * g / h if h > 0 and g < 0 else 0.0
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("folder")
    p.add_argument("--draws", type=int, default=DRAWS)
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    d = Path(a.folder)
    need = [d / "base" / "residuals.csv", d / "base" / "simulated.csv"]
    missing = [str(f) for f in need if not f.exists()]
    cands = sorted(d.glob("candidate-*/simulated.csv"))
    if missing or not cands:
        sys.exit(f"{NAME}: {a.folder}: no diagnosis folder (missing {', '.join(missing) or 'candidate-*/simulated.csv'})")
    if a.draws < 10:
        sys.exit(f"{NAME}: --draws {a.draws}: at least 10")
    base_res, base_sim = pd.read_csv(need[0]), pd.read_csv(need[1])
    if "curve" in base_res and base_res["curve"].notna().any() and (base_res["curve"].dropna().astype(str) != "").any():
        sys.exit(f"{NAME}: {need[0]}: holds curve rows (whitened with their covariance); this script takes r / se only")
    step = 1.0
    if (d / "diagnosis.json").exists():
        step = float(json.loads((d / "diagnosis.json").read_text()).get("step", 1.0))
    noise = NoiseModel(var=dict(zip(base_res["row"], residual_variance(base_res).astype(float))))
    moved = {f.parent.name.removeprefix("candidate-"): pd.read_csv(f) for f in cands}
    st = ranking_stability(base_res, base_sim, moved, step, noise, draws=a.draws)
    ranking = pd.read_csv(d / "ranking.csv") if (d / "ranking.csv").exists() else None
    lm = dict(zip(ranking["candidate"], ranking["LM"])) if ranking is not None else {}
    single = one_seed_lms(base_res, base_sim, moved, step, noise)
    st["LM"] = st["candidate"].map(lm)
    st = st.sort_values("share_ranked_first", ascending=False, ignore_index=True)
    for _, r in st.iterrows():
        seeds = ", ".join(f"{k}: {v:.0f}" for k, v in single[r["candidate"]].items())
        print(f"{r['candidate']:22s} LM {r['LM']:8.1f}  sd over resamples {r['LM_sd_seeds']:8.1f}  "
              f"first in {100 * r['share_ranked_first']:5.1f} %  one seed: {seeds}")
    if a.json:
        out = {"command": " ".join(["python", "benchmarks/ranking_stability.py", *(argv if argv is not None else sys.argv[1:])]),
               "rows": st.to_dict(orient="records"), "one_seed_LM": single}
        Path(a.json).write_text(json.dumps(out, indent=1, default=float) + "\n")
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
