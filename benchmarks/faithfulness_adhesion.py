"""Is the quick pull-off test faithful? Its pull-off force, and an adhesion effect's shift of it, against a slower setting.

    python benchmarks/faithfulness_adhesion.py [--preloads 40,80,120] [--seeds 4]
        [--effects LoadHistoryAdhesion,CapillaryBridge]
        [--full approach_speed=0.05,hold_time=10,relax_time=4,smooth_time=0.1] [--each]
        [--workers 2] [--work runs/faithfulness-adhesion] [--json benchmarks/results/faithfulness-adhesion.json]

The loop's ``adhesion`` target is the five-grain pull-off test (``riceomm.virtual.adhesion``) at
W/R 1.4 and the paper's preloads [mN], pulled at the paper's 1 mm/s (0.1 sigma/tau through the
physical scale), with quick choices the paper does not fix: the plunger approaches at 0.2 sigma/tau
until the contacts carry the preload, stays there 2 tau (0.2 s), the set-up relaxes 1 tau and the
force is averaged over 0.5 tau.
The full setting (``--full``, the test's parameter names) approaches 4 x slower, holds 5 x longer
(1 s), relaxes 4 tau (two relaxation times 1/friction) and averages over 0.1 tau (the paper's
100 Hz sampling is 0.1 tau). ``--each`` also runs every override of ``--full`` alone, to say which
one matters. Every run goes through ``compare``'s own ``simulate_adhesion``, the same seeds for
every model and setting (common random numbers).

Per preload, for the base model and each effect (at its default strength): the mean pull-off
force [mN] and its seed sd per setting, z = (quick - full) / se with se from both seed spreads
(simulation noise alone) and z_loop with the measured mean's standard error beside it (the noise the
loop assumes for the row: the paper's sd / sqrt(n) at that preload); for each effect also its shift (effect - base, seed by
seed) in each setting and z of the shifts' difference (the sensitivity the loop's score test
reads). |z_loop| < 2: the quick test predicts the full one within the loop's noise. Also the mean kinetic
temperature per phase relative to the set one, the contact pairs at the end of the hold and the held
force over the preload (mean and seed sd: how the start varies), and the time of one run [s] of each setting.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from riceomm.compare.calibration import calibrate
from riceomm.compare.simulate import of_setting, simulate_adhesion
from riceomm.effects import Model, available
from riceomm.engine import EngineSettings
from riceomm.measurements.dataset import load_paper_measurements
from riceomm.sweeps.catalog import Catalog
from riceomm.sweeps.runner import TaskRunner

sys.path.insert(0, str(Path(__file__).resolve().parent))
from faithfulness_molding import compare_settings as _compare_settings  # noqa: E402  the same statistics
from faithfulness_molding import numbers, parse_settings as _parse_settings, write_json  # noqa: E402

FULL = "approach_speed=0.05,hold_time=10,relax_time=4,smooth_time=0.1"
NAME = "faithfulness_adhesion.py"


def parse_settings(text: str) -> dict:
    """'key=value,...' -> {key: float or bool}, every key a parameter of the adhesion test, checked."""
    return _parse_settings(text, "adhesion", NAME)


def compare_settings(forces: dict, settings: list[str], models: list[str], measured_se: dict) -> pd.DataFrame:
    """forces[(model, setting)]: DataFrame of preload_mN, seed, value [mN]; the rows of
    :func:`faithfulness_molding.compare_settings` per preload [mN]."""
    return _compare_settings(forces, settings, models, measured_se, "preload_mN", "preload [mN]", "mN")


def setting_runs(work: Path, setting: str, params: dict) -> list[Path]:
    """The run folders of one setting under ``work/setting``: those whose point folder carries the
    setting's tag (an earlier invocation's other ``--full`` shares the folder ``work/full``)."""
    return [f.parent for f in (work / setting).rglob("result.json") if of_setting(f.parent.parent.name, params or None)]


def start_spread(runs: list[Path]) -> list[dict]:
    """Per preload [epsilon/sigma] over the runs' folders: mean and seed sd of the contact pairs at the end of
    the hold [1] and of the held force over the set preload [1] (how much the start varies from seed to seed)."""
    per = {}
    for d in runs:
        got = json.loads((d / "result.json").read_text())
        rows = {r["observable"]: r["value"] for r in got["rows"]}
        per.setdefault(round(got["params"]["preload"], 6), []).append(
            (rows["contact_pairs_preload"], rows["preload_force"] / got["params"]["preload"]))
    out = []
    for preload, v in sorted(per.items()):
        v = np.array(v)
        out.append({"preload [epsilon/sigma]": preload, "n": len(v),
                    "contact_pairs_mean [1]": float(v[:, 0].mean()), "contact_pairs_sd [1]": float(v[:, 0].std(ddof=1)),
                    "held_over_preload_mean [1]": float(v[:, 1].mean()),
                    "held_over_preload_sd [1]": float(v[:, 1].std(ddof=1))})
    return out


def temperatures(runs: list[Path], set_temperature: float) -> dict:
    """Mean kinetic temperature per phase over the runs' folders, relative to the set one."""
    per = {}
    for d in runs:
        got = json.loads((d / "result.json").read_text()).get("kinetic_temperature_mean [epsilon/k_B]", {})
        for phase, t in got.items():
            per.setdefault(phase, []).append(t / set_temperature)
    return {ph: {"mean": float(np.mean(v)), "max": float(np.max(v)), "n": len(v)} for ph, v in per.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preloads", default="40,80,120", help="preloads [mN] (the paper's Table 2)")
    ap.add_argument("--water-ratio", type=float, default=1.4)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--effects", default="LoadHistoryAdhesion,CapillaryBridge",
                    help="effects whose shift of the pull-off force is compared ('none': the base model only)")
    ap.add_argument("--full", default=FULL, help=f"the full setting: test parameters KEY=VALUE,... (default {FULL})")
    ap.add_argument("--each", action="store_true", help="also every override of --full alone")
    ap.add_argument("--workers", type=int, default=None, help="Dask workers (default one per core; 0: in this process)")
    ap.add_argument("--work", default="runs/faithfulness-adhesion", help="runs (reused when intact on a rerun)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    if a.seeds < 2:
        raise SystemExit(f"{NAME}: --seeds must be >= 2 (the noise is the seed spread)")
    preloads = numbers(a.preloads, "--preloads", NAME)
    full = parse_settings(a.full)
    effects = [] if a.effects == "none" else [e.strip() for e in a.effects.split(",") if e.strip()]
    unknown = [e for e in effects if e not in available()]
    if unknown:
        raise SystemExit(f"{NAME}: --effects: unknown {unknown}; known: {', '.join(available())}")
    settings = {"quick": {}, "full": full}
    if a.each and len(full) > 1:
        settings.update({k: {k: v} for k, v in full.items()})
    t0 = time.perf_counter()
    engine = EngineSettings(threads=1 if a.workers != 0 else None)  # one thread per worker: no oversubscription
    base = Model()
    scale = calibrate(base, engine=engine)
    models = {"base": base, **{e: base.with_effects({"type": e}) for e in effects}}
    cond = pd.DataFrame([{"water_ratio": a.water_ratio, "preload_mN": p} for p in preloads])
    seeds = list(range(1, a.seeds + 1))
    work = Path(a.work)
    runner = TaskRunner(work / "simulations", workers=a.workers, log=lambda *x: None)
    out = {"command": f"python benchmarks/{NAME} " + " ".join(sys.argv[1:] if argv is None else argv),
           "settings": settings, "preloads [mN]": preloads, "water_ratio": a.water_ratio, "seeds": seeds,
           "dt [tau]": engine.dt, "friction [1/tau]": engine.friction,
           "set_temperature [epsilon/k_B]": engine.temperature, "force_unit [mN per epsilon/sigma]":
           float(scale.force_N(1.0)) * 1e3, "run_s": {}, "temperature_over_set": {},
           "start_spread": {}}
    forces = {}
    for s, params in settings.items():
        for m, model in models.items():
            rows, _ = simulate_adhesion(model, scale, cond, seeds, work / s / m, engine, lambda *x: None,
                                        runner=runner, test_params=params or None)
            f = pd.DataFrame(rows)
            f["value"] = f["value"] * 1e3  # N -> mN
            forces[(m, s)] = f
    runs = Catalog(work / "simulations").table()
    for s, params in settings.items():  # per setting: kinetic temperatures, one run's own time on its worker [s]
        folders = setting_runs(work, s, params)
        out["temperature_over_set"][s] = temperatures(folders, engine.temperature)
        out["start_spread"][s] = {m: start_spread([f for f in folders if (work / s / m) in f.parents]) for m in models}
        where = {f.resolve() for f in folders}
        mine = runs[runs["out_dir"].map(lambda d: Path(d).resolve() in where)]
        out["run_s"][s] = float((mine["finished_at"] - mine["started_at"]).mean())
    meas = load_paper_measurements()
    meas = meas[(meas["observable"] == "grain_adhesion_force") & np.isclose(meas["water_ratio"], a.water_ratio)]
    measured_se = {float(r.preload_mN): 1e3 * r.sd / np.sqrt(r.n) for r in meas.itertuples()}  # N -> mN
    out["measured_se [mN]"] = measured_se
    table = compare_settings(forces, list(settings), list(models), measured_se)
    out["rows"] = table.to_dict(orient="records")
    out["max_abs_z"] = float(table["z"].abs().max())
    out["max_abs_z_loop"] = float(table["z_loop"].abs().max())
    if "z_shift" in table:
        out["max_abs_z_shift"] = float(table["z_shift"].abs().max())
    out["wall_s"] = time.perf_counter() - t0
    with pd.option_context("display.width", 200):
        print(table.round(3).to_string(index=False))
    for s in settings:
        temps = ", ".join(f"{ph} {v['mean']:.2f} (max {v['max']:.2f})" for ph, v in out["temperature_over_set"][s].items())
        print(f"{s}: {out['run_s'][s]:.1f} s per run (its worker's time, {a.workers if a.workers is not None else 'one per core'} "
              f"workers); kinetic temperature / set: {temps}")
    for s in settings:
        for m, spread in out["start_spread"][s].items():
            print(f"{s}, {m}: contact pairs " + ", ".join(f"{r['contact_pairs_mean [1]']:.1f} +- {r['contact_pairs_sd [1]']:.1f}"
                                                          for r in spread) + " (per preload, seed sd)")
    write_json(a.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
