"""Simulate the observables of the measurements with a chosen model (virtual lab tests).

A *target* is an observable with a method to simulate it (ForceBalance's idea): each takes the
model (``riceomm.effects.Model``: every target simulates all its effects), the physical scale, the
conditions to simulate and replicate seeds, and returns long rows ``observable, <conditions>,
value, unit, seed`` in the measurement's unit, and the effects that its runs recorded.
"""

from __future__ import annotations

import json
import zlib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from ..analysis.curves import cubic_fit_inflection
from ..effects import Model
from ..physical import PhysicalScale
from ..engine import RunFailedError, SimulationBlewUpError
from ..protocols.compression import CompressionSpec, RunConfig
from ..protocols.sweep import load_system
from ..sweeps.tasks import compression_task, virtual_task
from ..virtual.adhesion import PARAMS as ADHESION_PARAMS
from ..virtual.molding import PARAMS as MOLDING_PARAMS
from ..virtual.params import resolve
from .calibration import grain_curve, grain_modulus


def condition_seed(seed: int, condition: str) -> int:
    """The seed of replicate ``seed`` at ``condition`` (a label): the same for every model (common random
    numbers between models), different between conditions. With one seed for every condition the
    replicates' errors were shared across conditions (pull-off forces at 40, 80, 120 mN from one seed
    correlated 0.7-0.8), which the per-row noise model does not know: measured strengths came out
    2-3 sd off. Deterministic (CRC32), in [1, 2^31 - 1)."""
    return 1 + zlib.crc32(f"{condition}/seed{int(seed)}".encode()) % (2 ** 31 - 2)


def recorded_effects(record: Path) -> list[str]:
    """Effect names a finished run or test point wrote down (run.json or point.json)."""
    d = json.loads(Path(record).read_text())
    if "effects" in d:
        return list(d["effects"])
    return Model.from_dict(d["config"]["model"]).names()


def check_recorded(tasks, acting: list[Model], record: str) -> None:
    """Each task's run recorded the effects of its acting model (``record``: run.json or point.json)."""
    for t, m in zip(tasks, acting):
        used = recorded_effects(Path(t["out_dir"]) / record)
        if used != m.names():
            raise RuntimeError(f"{t['out_dir']}: the run simulated {used}, not the model's {m.names()}")


def simulate_modulus(model: Model, scale: PhysicalScale, conditions: pd.DataFrame, seeds, out_dir, engine, log):
    """Apparent grain modulus [kPa] per water ratio (quasi-static: deterministic, one replicate)."""
    rows = []
    for wr in sorted(conditions["water_ratio"].dropna().unique()):
        e = grain_modulus(model, float(wr), engine)
        rows.append({"observable": "grain_apparent_modulus", "water_ratio": float(wr),
                     "value": float(scale.stress_kPa(e)), "unit": "kPa", "seed": 0})
    return rows, model.names()


def _run(runner, tasks, what: str) -> list[dict]:
    """Run tasks through the sweep engine; a failed run stops the comparison with its reason."""
    results = runner.run(tasks, what)
    for t, r in zip(tasks, results):
        if r["status"] != "done":
            raise RunFailedError(f"{what}: run {t['label']} seed {t['seed']} failed: {r['error']}")
    return results


def ball_compression(quick: bool) -> CompressionSpec:
    """The rice-ball compression of the ball targets: quick (8 grains, 0.02 /tau, to true strain 0.5:
    engineering 0.39) or the paper's (27 grains, 0.005 /tau, to true strain 0.8).

    The quick rate is the fastest that is faithful: ``benchmarks/faithfulness.py`` measured the quick
    curve against the paper-size one (27 grains, 0.005 /tau, 3 seeds each) within |z| <= 1.3 at
    engineering strains 0.05-0.35 at 0.02 /tau (kinetic temperature 1.1-2.2 x the set one), while
    the former 0.2 /tau was 3-7 times stiffer (z 2.6-4.8) at 2.4-14 x the set temperature."""
    if quick:
        return CompressionSpec(compression_rate=0.02, total_steps=25_000, output_interval=500, max_strain=0.5)
    return CompressionSpec(compression_rate=0.005, total_steps=400_000, output_interval=1000, max_strain=0.8)


def ball_runs(model: Model, water_ratio: float, seeds, out_dir, engine, quick=True, runner=None,
              compression: CompressionSpec | None = None) -> list[pd.DataFrame]:
    """Frames of the rice-ball compression of ``model`` with grains of ``water_ratio``, one per seed
    (the runs of every ball target: made once, reused through the catalog); ``compression`` replaces
    :func:`ball_compression` (the faithfulness benchmark)."""
    grain, packing = load_system("quick8" if quick else "paper27")
    grain = replace(grain, water_ratio=float(water_ratio))
    comp = compression or ball_compression(quick)
    wr = "" if water_ratio == 1.4 else f"-wr{water_ratio:g}"
    model = model.acting_for(water_ratio)  # without effects adding nothing there: shared runs
    tasks = []
    for seed in seeds:
        run_seed = seed if water_ratio == 1.4 else condition_seed(seed, f"ball{wr}")  # 1.4: the protocol's seeds
        cfg = RunConfig(name=f"seed{seed}" if run_seed == seed else f"seed{seed}-s{run_seed}", model=model,
                        seed=run_seed, grain=grain,
                        packing=replace(packing, seed=run_seed), compression=comp, engine=engine)
        setting = f"{'quick' if quick else 'full'}-rate{comp.compression_rate:g}"  # a new setting, a new folder
        tasks.append(compression_task(cfg, Path(out_dir) / f"ball{wr}" / f"model-{model.key()}" / setting / cfg.name,
                                      Path(out_dir) / "packings", "compare:ball", f"ball{wr}-{model.key()}"))
    _run(runner, tasks, "rice-ball compression")
    check_recorded(tasks, [model] * len(tasks), "run.json")
    return [pd.read_csv(Path(t["out_dir"]) / "frames.csv") for t in tasks]


def simulate_ball_inflection(model: Model, scale, conditions, seeds, out_dir, engine, log, quick=True, runner=None):
    """Inflection strain of the rice-ball compression curve (the core protocol), per seed."""
    rows, frames = [], []
    for seed, df in zip(seeds, ball_runs(model, 1.4, seeds, out_dir, engine, quick, runner)):
        df["stress [kPa]"] = scale.stress_kPa(df["stress_zz [epsilon/sigma^3]"])
        frames.append(df)
        ip = cubic_fit_inflection(df["strain"], df["stress [kPa]"])
        if ip is None:
            log(f"rice-ball compression seed {seed}: no inflection point in the curve; this replicate is dropped")
            rows.append({"observable": "rice_ball_inflection_strain", "value": float("nan"), "unit": "1", "seed": seed,
                         "dropped": "no inflection point in the curve"})
            continue
        rows.append({"observable": "rice_ball_inflection_strain", "value": ip[0], "unit": "1", "seed": seed})
        rows.append({"observable": "rice_ball_inflection_stress", "value": ip[1], "unit": "kPa", "seed": seed})
    return rows, pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(), model.names()


def _curve_points(conditions: pd.DataFrame, top: float, what: str):
    """(water ratio simulated, water ratio as measured (NaN: not stated, simulated at 1.4), sorted strains)
    per curve of ``conditions``; a condition the curve tests do not simulate is refused."""
    for c in ("fill_mass_g", "speed_mm_s", "preload_mN"):
        if c in conditions and conditions[c].notna().any():
            raise ValueError(f"{what}: rows with {c} set; the curve tests simulate the water ratio and the strain "
                             f"only (leave {c} empty)")
    c = conditions.assign(_wr=conditions["water_ratio"].astype(float).fillna(-1.0))
    for wr, g in c.groupby("_wr"):
        strains = np.sort(g["strain"].astype(float).unique())
        if strains.max() > top + 1e-9:
            raise ValueError(f"{what}: measured engineering strain {strains.max():g} beyond the simulated test's "
                             f"{top:.3g}")
        yield (1.4, np.nan, strains) if wr < 0 else (float(wr), float(wr), strains)


def simulate_ball_curve(model: Model, scale, conditions, seeds, out_dir, engine, log, quick=True, runner=None):
    """Rice-ball stress [kPa] at the measured engineering strains (``rice_ball_stress`` rows), per water ratio
    and seed: the compression's stress_zz, linearly interpolated between frames. The compression's
    ``max_strain`` is a true (log) strain: the quick test reaches engineering strain 1 - exp(-0.5) = 0.39."""
    rows = []
    top = 1.0 - np.exp(-ball_compression(quick).max_strain)
    for wr, wr_row, strains in _curve_points(conditions, top, "rice_ball_stress"):
        for seed, df in zip(seeds, ball_runs(model, wr, seeds, out_dir, engine, quick, runner)):
            if strains.max() > df["strain"].max() + 1e-3:
                raise SimulationBlewUpError(f"rice_ball_stress: the compression of seed {seed} ended at engineering "
                                            f"strain {df['strain'].max():.3g}, short of the measured {strains.max():g}")
            stress = np.interp(strains, df["strain"], scale.stress_kPa(df["stress_zz [epsilon/sigma^3]"]))
            rows += [{"observable": "rice_ball_stress", "water_ratio": wr_row, "strain": float(e), "value": float(v),
                      "unit": "kPa", "seed": seed} for e, v in zip(strains, stress)]
    return rows, model.names()


def simulate_grain_curve(model: Model, scale, conditions, seeds, out_dir, engine, log):
    """Single-grain compression stress [kPa] at the measured strains per water ratio (quasi-static:
    deterministic, one replicate)."""
    rows = []
    for wr, wr_row, strains in _curve_points(conditions, 0.8, "grain_compression_stress"):
        curve = grain_curve(model, wr, tuple(np.round(strains, 9)), engine)
        rows += [{"observable": "grain_compression_stress", "water_ratio": wr_row, "strain": float(e),
                  "value": float(scale.stress_kPa(v)), "unit": "kPa", "seed": 0} for e, v in curve]
    return rows, model.names()


def key_float(x) -> float:
    """A value derived through the calibrated physical scale, rounded to 10 significant digits: it keys a
    run's cache, and the last bits of the scale's calibration (a simulation) must not make a new run."""
    return float(f"{float(x):.10g}")


#: Parameters of the adhesion test that a condition and a replicate set (``test_params`` may not).
ADHESION_CONDITION_PARAMS = ("water_ratio", "preload", "seed")
#: The same for the moulding test (the moulding stress and tau come from the physical scale).
MOLDING_CONDITION_PARAMS = ("water_ratio", "fill_mass_g", "speed_mm_s", "tau_s", "molding_stress", "seed")
#: The quick scale's moulding setting (moulding test parameters; {}: the test's defaults). A cheaper one,
#: such as its own time step ``dt`` [tau], only where ``benchmarks/faithfulness_molding_settings.py``
#: shows it equivalent in the void fraction's levels and in every candidate's shift of it.
QUICK_MOLDING_SETTING: dict = {}
CONDITION_PARAMS = {"adhesion": ADHESION_CONDITION_PARAMS, "molding": MOLDING_CONDITION_PARAMS}
TEST_PARAMS = {"adhesion": ADHESION_PARAMS, "molding": MOLDING_PARAMS}


def setting_tag(test_params: dict | None) -> str:
    """The suffix of a run folder made with other test parameters than the defaults ("" for none)."""
    return f"-test{zlib.crc32(json.dumps(test_params, sort_keys=True).encode()):08x}" if test_params else ""


def of_setting(condition_folder: str, test_params: dict | None) -> bool:
    """Whether a condition folder's name (``label`` + :func:`setting_tag`) is one of the setting ``test_params``."""
    tag = setting_tag(test_params)
    return condition_folder.endswith(tag) if tag else "-test" not in condition_folder


def check_test_params(kind: str, test_params: dict) -> None:
    """Refuse (ValueError) an unknown name, a bad value, or a parameter the conditions and seeds set
    (:data:`CONDITION_PARAMS`) among ``test_params`` of virtual test ``kind`` ("adhesion", "molding")."""
    fixed = sorted(set(CONDITION_PARAMS[kind]) & set(test_params))
    if fixed:
        raise ValueError(f"simulate_{kind}: test_params {fixed} come from the conditions and seeds")
    resolve(TEST_PARAMS[kind], test_params, kind)


def simulate_adhesion(model: Model, scale: PhysicalScale, conditions: pd.DataFrame, seeds, out_dir, engine, log,
                      runner=None, test_params: dict | None = None):
    """Pull-off force [N] per water ratio and preload [mN] (Table 2), one run per seed. ``test_params``:
    further parameters of the adhesion test (``riceomm.virtual.adhesion.PARAMS``, e.g. a longer
    ``hold_time`` [tau]); not water_ratio, preload or seed, which come from the conditions."""
    check_test_params("adhesion", test_params or {})
    keys = conditions[["water_ratio", "preload_mN"]].dropna().drop_duplicates()
    tasks, conds, acting = [], [], []
    for _, c in keys.iterrows():
        preload = key_float(scale.force_reduced(c["preload_mN"] * 1e-3))
        run_model = model.acting_for(c["water_ratio"])
        for seed in seeds:
            label = f"wr{c['water_ratio']:g}_p{c['preload_mN']:g}"
            params = {**(test_params or {}), "water_ratio": float(c["water_ratio"]), "preload": preload,
                      "seed": condition_seed(seed, f"adhesion/{label}")}
            point = (Path(out_dir) / "adhesion" / f"model-{run_model.key()}" / (label + setting_tag(test_params))
                     / f"seed{seed}-s{params['seed']}")
            tasks.append(virtual_task("adhesion", params, run_model, engine, point, "compare:adhesion", label))
            conds.append((c, seed))
            acting.append(run_model)
    results = _run(runner, tasks, "adhesion test") if tasks else []
    check_recorded(tasks, acting, "point.json")
    rows = []
    for (c, seed), t, r in zip(conds, tasks, results):
        f = {x["observable"]: x["value"] for x in r["summary"]}["pull_off_force"]
        rows.append({"observable": "grain_adhesion_force", "water_ratio": float(c["water_ratio"]),
                     "preload_mN": float(c["preload_mN"]), "value": float(scale.force_N(f)), "unit": "N",
                     "seed": seed})
    return rows, model.names() if tasks else []


def simulate_molding(model: Model, scale: PhysicalScale, conditions: pd.DataFrame, seeds, out_dir, engine, log,
                     molding_stress_kpa: float = 3.5, quick=True, runner=None, test_params: dict | None = None):
    """Void fraction and coordination number after moulding per fill mass [g] and speed [mm/s] (Tables 3-6).

    The moulding stops at ``molding_stress_kpa`` (the middle of the paper's 2-5 kPa) through the
    calibrated stress unit; the lid speed maps to a rate through the same tau as the rest.
    ``test_params``: further parameters of the moulding test (``riceomm.virtual.molding.PARAMS``, e.g.
    its own time step ``dt`` [tau]); not those of :data:`MOLDING_CONDITION_PARAMS`. None: the loop's
    setting, :data:`QUICK_MOLDING_SETTING` at the quick scale (``{}``: the test's own defaults).
    """
    if test_params is None:
        test_params = dict(QUICK_MOLDING_SETTING) if quick else {}
    check_test_params("molding", test_params)
    keys = conditions[["water_ratio", "fill_mass_g", "speed_mm_s"]].dropna().drop_duplicates()
    tasks, conds, acting = [], [], []
    for _, c in keys.iterrows():
        run_model = model.acting_for(c["water_ratio"])
        for seed in seeds:
            params = {**test_params, "fill_mass_g": float(c["fill_mass_g"]),
                      "speed_mm_s": float(c["speed_mm_s"]), "tau_s": scale.tau_s,
                      "molding_stress": key_float(scale.stress_reduced(molding_stress_kpa)),
                      "water_ratio": float(c["water_ratio"])}
            label = f"wr{c['water_ratio']:g}_m{c['fill_mass_g']:g}_v{c['speed_mm_s']:g}"
            params["seed"] = condition_seed(seed, f"molding/{label}")
            point = (Path(out_dir) / "molding" / f"model-{run_model.key()}" / (label + setting_tag(test_params))
                     / f"seed{seed}-s{params['seed']}")
            tasks.append(virtual_task("molding", params, run_model, engine, point, "compare:molding", label,
                                      {"system": "quick8" if quick else "paper27",
                                       "packing_cache": Path(out_dir) / "packings"}))
            conds.append((c, seed))
            acting.append(run_model)
    results = _run(runner, tasks, "moulding test") if tasks else []
    check_recorded(tasks, acting, "point.json")
    rows = []
    for (c, seed), t, r in zip(conds, tasks, results):
        got = {x["observable"]: x["value"] for x in r["summary"]}
        for obs, name in (("void_fraction", "rice_ball_void_fraction"),
                          ("coordination_number", "rice_ball_coordination_number")):
            rows.append({"observable": name, "water_ratio": float(c["water_ratio"]),
                         "fill_mass_g": float(c["fill_mass_g"]), "speed_mm_s": float(c["speed_mm_s"]),
                         "value": float(got[obs]), "unit": "1", "seed": seed})
    return rows, model.names() if tasks else []
