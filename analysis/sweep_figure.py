"""A paper-style figure of a finished sweep: the mean stress-strain curve of every sweep point with the
band of its replicate seeds, and a table of the stress at chosen strains (mean, sd, n seeds).

    python analysis/sweep_figure.py SWEEP_DIR --param epsilon --unit epsilon --title "Fig. 9" --out DIR/fig9 \
        [--archive DIR/runs/sim2.csv.gz]

Reads the sweep's catalog (``SWEEP_DIR/catalog.sqlite``: runs marked done, their folders) and each
run's frames.csv. Writes ``OUT.png``, ``OUT_curves.csv`` (per point: strain grid [1], mean and sd of
stress_zz [epsilon/sigma^3] over seeds, n seeds) and ``OUT_summary.csv`` (per point and strain
0.1 ... 0.7: mean, sd, n) and ``OUT_trend.csv`` (per strain: slope of the runs' stress on the swept
value with its se, t, p, and Spearman's rho); with ``--onset`` also ``OUT_onset.csv`` and
``OUT_onset_trend.csv`` (the strain at which each run first reaches a stress). The band is +-1 sd
over the seeds; which spread that is (packings and noise, or noise alone) follows from the sweep's
seeds: with ``packing_seed`` unset, each seed is its own packing.

``--archive F.csv.gz`` also writes every finished run's frames (the columns of :data:`ARCHIVED`, with
the swept value and the seed) into one compressed CSV: small enough for the repository, so that runs
made on a machine that does not last are kept. ``SWEEP_DIR`` may be such an archive (one file, or
several joined by commas: runs from several working periods), instead of a sweep folder.
"""

from __future__ import annotations

import argparse
import gzip
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from riceomm.sweeps import Catalog  # noqa: E402

STRESS = "stress_zz [epsilon/sigma^3]"
STRAINS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7)
#: Frame columns kept in an archive (units in the names).
ARCHIVED = ("step", "time [tau]", "strain", STRESS, "stress_zz_virial [epsilon/sigma^3]",
            "kinetic_temperature [epsilon/k_B]", "coordination_number")


def load_archive(paths: str) -> pd.DataFrame:
    """Frames of archived runs (comma-separated .csv.gz files); a run in two files is refused."""
    parts = []
    for p in (p for p in paths.split(",") if p):
        if not Path(p).is_file():
            raise SystemExit(f"{p}: no such archive")
        parts.append(pd.read_csv(p))
    df = pd.concat(parts, ignore_index=True)
    runs = [set(map(tuple, p[["value", "seed"]].drop_duplicates().to_numpy())) for p in parts]
    twice = set.intersection(*runs) if len(runs) > 1 else set()
    if twice:
        raise SystemExit(f"{paths}: runs (value, seed) {sorted(twice)} are in more than one archive")
    return df


def load(sweep_dir: Path, param: str) -> pd.DataFrame:
    if str(sweep_dir).endswith(".csv.gz"):
        return load_archive(str(sweep_dir))
    cat = Catalog(sweep_dir, create=False)
    rows = [r for r in cat.rows() if r["status"] == "done"]
    cat.close()
    frames = []
    for r in rows:
        df = pd.read_csv(Path(r["out_dir"]) / "frames.csv")
        df["value"] = json.loads(r["params"])[param]
        df["seed"] = r["seed"]
        frames.append(df[[*ARCHIVED, "value", "seed"]])
    if not frames:
        raise SystemExit(f"{sweep_dir}: no finished run")
    return pd.concat(frames, ignore_index=True)


def curves(df: pd.DataFrame, grid: np.ndarray) -> pd.DataFrame:
    out = []
    for v, g in df.groupby("value"):
        ys = []
        for _s, run in g.groupby("seed"):
            run = run.sort_values("strain")
            y = np.interp(grid, run["strain"], run[STRESS], right=np.nan)
            ys.append(y)
        ys = np.array(ys)
        n = np.sum(np.isfinite(ys), axis=0)
        mean = np.nanmean(ys, axis=0) if len(ys) else grid * np.nan
        sd = np.nanstd(ys, axis=0, ddof=1) if len(ys) > 1 else np.zeros_like(grid)
        out.append(pd.DataFrame({"value": v, "strain": grid, "stress_mean [epsilon/sigma^3]": mean,
                                 "stress_sd [epsilon/sigma^3]": sd, "n_seeds": n}))
    return pd.concat(out, ignore_index=True)


def trend(df: pd.DataFrame, strains, log_x: bool = False, column: str = STRESS) -> pd.DataFrame:
    """Per strain: how ``column`` (stress_zz [epsilon/sigma^3] unless named) of the single runs depends on
    the swept value - least-squares slope (on the value, or on its log) with its standard error, t and p,
    Spearman's rho, and the mean of ``column`` per swept value."""
    from scipy import stats

    rows = []
    for e in strains:
        xs, ys, vs = [], [], []
        for (v, _s), run in df.groupby(["value", "seed"]):
            run = run.sort_values("strain")
            if run["strain"].max() >= e:
                vs.append(v)
                xs.append(np.log(v) if log_x else v)
                ys.append(float(np.interp(e, run["strain"], run[column])))
        if len(set(xs)) < 2:
            continue
        fit = stats.linregress(xs, ys)
        rho, p_rho = stats.spearmanr(xs, ys)
        unit = column[column.index("[") + 1:column.index("]")] if "[" in column else "1"
        row = {"strain": e, "runs": len(xs), f"slope [{unit} per unit]": fit.slope,
               "slope_se": fit.stderr, "t": fit.slope / fit.stderr if fit.stderr else np.nan,
               "p_slope": fit.pvalue, "spearman_rho": rho, "p_spearman": p_rho}
        if column != STRESS:
            means = pd.Series(ys).groupby(pd.Series(vs)).mean()
            row.update({f"mean at {v:g}": m for v, m in means.items()})
        rows.append(row)
    return pd.DataFrame(rows)


def onset(df: pd.DataFrame, thresholds) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per run and threshold [epsilon/sigma^3]: the first strain [1] at which stress_zz reaches it (NaN:
    never, within the run); and per threshold the least-squares slope of onset on the swept value with
    its se and p, and Spearman's rho (runs that never reach it left out, and counted)."""
    from scipy import stats

    rows = []
    for (v, s), run in df.groupby(["value", "seed"]):
        run = run.sort_values("strain")
        y, e = run[STRESS].to_numpy(), run["strain"].to_numpy()
        for th in thresholds:
            hit = np.nonzero(y >= th)[0]
            at = np.nan
            if len(hit):
                k = hit[0]
                at = e[k] if k == 0 else float(np.interp(th, [y[k - 1], y[k]], [e[k - 1], e[k]]))
            rows.append({"value": v, "seed": s, "threshold [epsilon/sigma^3]": th, "onset_strain": at})
    per_run = pd.DataFrame(rows)
    tr = []
    for th, g in per_run.groupby("threshold [epsilon/sigma^3]"):
        ok = g.dropna(subset=["onset_strain"])
        row = {"threshold [epsilon/sigma^3]": th, "runs": len(ok), "runs_never": int(len(g) - len(ok))}
        if ok["value"].nunique() >= 2:
            fit = stats.linregress(ok["value"], ok["onset_strain"])
            rho, p_rho = stats.spearmanr(ok["value"], ok["onset_strain"])
            row.update({"slope [strain per unit]": fit.slope, "slope_se": fit.stderr, "p_slope": fit.pvalue,
                        "spearman_rho": rho, "p_spearman": p_rho})
        tr.append(row)
    return per_run, pd.DataFrame(tr)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep")
    ap.add_argument("--param", required=True, help="the swept parameter (its name in the catalog's params)")
    ap.add_argument("--unit", default="", help="its unit, for the legend")
    ap.add_argument("--title", default="")
    ap.add_argument("--out", required=True, help="output path without suffix")
    ap.add_argument("--trend-strains", default="0.1,0.2,0.3,0.4,0.5,0.6,0.7",
                    help="strains [1] at which the trend of stress with the swept value is tested")
    ap.add_argument("--log-x", action="store_true", help="test the trend against log(value) (rates)")
    def thresholds(text):
        try:
            return [float(x) for x in text.split(",")] if text else []
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: give numbers [epsilon/sigma^3] joined by commas") from None

    def archive(text):
        if not text.endswith(".csv.gz"):
            raise argparse.ArgumentTypeError(f"{text!r}: an archive's name ends in .csv.gz (so it is read back as one)")
        return text

    ap.add_argument("--archive", type=archive, help="also write the finished runs' frames to this .csv.gz")
    ap.add_argument("--onset", type=thresholds, default=[], help="stress thresholds [epsilon/sigma^3], comma-separated: the strain "
                                               "at which each run first reaches each (OUT_onset.csv, OUT_onset_trend.csv)")
    ap.add_argument("--cn-strains", default="", help="strains [1] at which the trend of the grain coordination "
                    "number [1] with the swept value is tested too (OUT_cn_trend.csv)")
    a = ap.parse_args(argv)
    df = load(Path(a.sweep), a.param)
    if a.archive:
        Path(a.archive).parent.mkdir(parents=True, exist_ok=True)
        text = df.to_csv(index=False, float_format="%.6g")
        runs = df.groupby(['value', 'seed']).ngroups
        if Path(a.archive).is_file() and gzip.open(a.archive, "rt").read() == text:
            print(f"{a.archive}: unchanged ({runs} runs), not rewritten")
        else:  # gzip bytes carry a time stamp: rewritten only when the frames differ
            with gzip.open(a.archive, "wt") as f:
                f.write(text)
            print(f"wrote {a.archive}: {runs} runs")
    grid = np.round(np.arange(0.0, df["strain"].max() + 1e-9, 0.01), 4)
    cv = curves(df, grid)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cv.to_csv(f"{out}_curves.csv", index=False)
    summ = cv[np.isin(cv["strain"], STRAINS)].rename(columns={"stress_mean [epsilon/sigma^3]": "stress_mean",
                                                              "stress_sd [epsilon/sigma^3]": "stress_sd"})
    summ = summ.rename(columns={"stress_mean": "stress_mean [epsilon/sigma^3]", "stress_sd": "stress_sd [epsilon/sigma^3]",
                                "value": f"{a.param} [{a.unit}]" if a.unit else a.param})
    summ.to_csv(f"{out}_summary.csv", index=False)
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=120)
    for v, g in cv.groupby("value"):
        ok = g["n_seeds"] > 0
        line, = ax.plot(g["strain"][ok], g["stress_mean [epsilon/sigma^3]"][ok],
                        label=f"{a.param} = {v:g}" + (f" {a.unit}" if a.unit else "") + f" ({int(g['n_seeds'].max())} seeds)")
        ax.fill_between(g["strain"][ok], (g["stress_mean [epsilon/sigma^3]"] - g["stress_sd [epsilon/sigma^3]"])[ok],
                        (g["stress_mean [epsilon/sigma^3]"] + g["stress_sd [epsilon/sigma^3]"])[ok],
                        color=line.get_color(), alpha=0.2, lw=0)
    ax.set_xlim(0, float(df["strain"].max()))
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set_xlabel("engineering strain [1]")
    ax.set_ylabel("stress_zz [epsilon/sigma^3] (symlog)")
    ax.set_title(a.title or f"sweep of {a.param}: mean over seeds, band +-1 sd")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(f"{out}.png")
    tr = trend(df, [float(x) for x in a.trend_strains.split(",")], a.log_x)
    tr.to_csv(f"{out}_trend.csv", index=False)
    print(summ.to_string(index=False))
    print(tr.to_string(index=False))
    if a.cn_strains:
        cn = trend(df, [float(x) for x in a.cn_strains.split(",")], a.log_x, column="coordination_number")
        cn.to_csv(f"{out}_cn_trend.csv", index=False)
        print(cn.to_string(index=False))
    if a.onset:
        per_run, otr = onset(df, a.onset)
        summ_on = per_run.groupby(["threshold [epsilon/sigma^3]", "value"])["onset_strain"].agg(
            ["mean", "std", "count"]).reset_index().rename(columns={"value": f"{a.param} [{a.unit}]" if a.unit else a.param})
        summ_on.to_csv(f"{out}_onset.csv", index=False)
        otr.to_csv(f"{out}_onset_trend.csv", index=False)
        print(summ_on.to_string(index=False))
        print(otr.to_string(index=False))
    print(f"wrote {out}.png, {out}_curves.csv, {out}_summary.csv, {out}_trend.csv")


if __name__ == "__main__":
    main()
