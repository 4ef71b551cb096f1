r"""Rice-ball moulding (the paper's Tables 3-6): loose fill -> compression -> hold -> release.

The experiment: ``fill_mass_g`` (20-28 g) of cooked rice in a ring of 40 mm diameter, pressed
by a lid at ``speed_mm_s`` (0.1-10 mm/s) into a cylinder 40 mm x 20 mm (moulding stress 2-5 kPa),
left 5 minutes, released; then void fraction (Eq. 1, Tables 3-4) and coordination number
(X-ray CT, Tables 5-6) are measured.

The model (reduced units; Langevin NVT at the engine's temperature):

1. **Loose fill.** The system file's grains (``quick8``: 8, ``paper27``: 27) packed with
   :func:`riceomm.model.packing.pack` to the initial free-volume fraction that the fill mass
   gives (mapping below); packings are cached and shared by all speeds of one mass. A cell whose
   height falls below twice the largest cut-off before ``max_strain`` is simulated as copies
   stacked along z from the start, each with its own noise (16 grains for ``quick8``), or, with
   ``image_shifts`` true, as one cell on the pair kernel's image shifts (the compression run's way,
   where every periodic force is riceomm's pair kernel and the cell stays above one cut-off; 1.6 x
   cheaper, but not the same test: at 20 g the single 8-grain cell, whose grains end up touching
   their own images, leaves +0.07 more void, ``benchmarks/faithfulness_molding_settings.py
   --reference image_shifts=true --other image_shifts=false``). The observables after moulding are measured on the stacked
   periodic images in both cases, so a grain touching its own image counts as a contact.
2. **Moulding.** The periodic cell is compressed along z at a constant lid speed, i.e. a constant
   engineering strain rate ``Lz(t) = Lz0 (1 - rate t)``, with the lateral edges fixed (a confined
   mould: Poisson ratio 0; the lateral periodic images stand in for the ring wall), grain centres
   following affinely every ``rescale_interval`` steps, until the grain-level stress
   ``stress_zz`` (:func:`riceomm.analysis.stress.context_stress_zz`: the grain-level stress of
   :func:`~riceomm.analysis.stress.grain_stress` from the live Context, kinetic part included, averaged
   over ``stress_window`` or ``stress_window_strain`` of strain, whichever is shorter, a full
   window) reaches ``molding_stress``, or the strain reaches ``max_strain``. At high speed the
   stress includes the packing's dynamic (rate-dependent) resistance, so the lid stops earlier:
   the model's counterpart of the paper's finding that fast moulding leaves more void.
3. **Hold.** The cell is kept for ``hold_time`` (stress relaxation; the paper: 5 minutes).
4. **Release.** The lid is lifted: while the packing still pushes (averaged stress_zz > 0) the
   cell height grows at up to ``release_rate`` (default :data:`RELEASE_RATE`, whatever the
   moulding speed and tau_s), in proportion to stress / moulding stress; it never shrinks (the lid does not pull). The release ends when the stress has fallen
   below ``release_tolerance`` x the moulding stress, or after ``release_time``; then
   ``final_relax_time`` at the final cell. The paper takes the ball out of the ring 5 minutes
   after moulding and measures it free, so the release is a means to a load-free ball, not a
   condition; ``released``, ``release_duration`` and ``release_end_stress`` say how far it got.
   (Method version 1 lifted the lid at the moulding rate: at 1 mm/s its 10 tau release left
   60 % of the moulding stress on the packing.) The packing creeps while it is released, so the
   void fraction depends on how fast the lid goes, and a lid faster than the packing follows tears
   it apart (``benchmarks/molding_release.py``): the release's rate is a model time scale, part of
   the test's definition, not a physical speed.

Observables (dimensionless unless stated): ``void_fraction`` (Eq. 1 analogue:
1 - grain body volume / cell volume, :func:`riceomm.analysis.freevolume.void_fraction`),
``free_volume_fraction`` (probe-bead measure of the packings), ``coordination_number``,
``contact_area_per_pair`` and ``contact_area_per_grain`` [mm^2] (the paper's Fig. 5; the patch
definition of :func:`riceomm.analysis.contacts.contact_areas`, sigma in mm from the grain's Table 1
length, :func:`riceomm.physical.sigma_mm_for`), all after the release; ``void_fraction_molded`` at the end
of the hold; ``initial_free_volume``, ``initial_void_fraction`` of the fill;
``molding_strain`` (largest engineering strain), ``final_strain`` (after release),
``spring_back`` (their difference); ``molding_stress_reached``, ``hold_end_stress`` and
``release_end_stress`` [epsilon/sigma^3]; ``stress_reached`` (1 if the moulding stress was
reached before ``max_strain``); ``released`` (1 if the release met its tolerance before
``release_time``); ``compression_rate`` [1/tau]; ``molding_time`` and ``release_duration`` [tau].

Mapping from the paper's moulding conditions (all in this block; ``riceomm.physical`` uses the
same mould and grain density):

* **Fill mass -> initial free volume.** The fill of ``fill_mass_g`` grams occupies the ring up to
  the loose fill height ``fill_height_mm`` (default 30 mm, 1.5 x the moulded height: the heap
  before the lid closes) with grain matter of density :data:`GRAIN_DENSITY_G_CM3`
  (0.845 g/cm^3 mean bulk density / (1 - 0.30 void) = 1.21 g/cm^3), so

  .. math:: \phi_0 = 1 - \frac{m}{\rho_g\,\pi (D/2)^2 h_{fill}}

  20, 24, 28 g -> 0.56, 0.47, 0.39: more mass in the same mould is a denser start. The model's
  free-volume fraction stands for the fill's void fraction, as in the paper's Simulation 3.
  With ``fill_height_mm = 20`` (the closed mould itself) the same formula gives 0.34, 0.20,
  0.08 - the moulded density, too dense for a loose fill of the model.
* **Speed -> compression rate.** The lid speed over the mould height 20 mm is the engineering
  strain rate in 1/s; one tau lasts ``tau_s`` seconds (default 0.1 s, as ``riceomm.physical``:
  the paper's model rate 0.005/tau is then 1 mm/s), so ``rate [1/tau] = speed_mm_s x tau_s / 20``:
  0.1 ... 10 mm/s -> 0.0005 ... 0.05 /tau, the range of the paper's Simulation 4. ``compare`` and
  ``diagnose`` at the quick scale simulate the 10 mm/s moulding only (0.1 mm/s is 10^6 steps at
  dt 0.001) and name the conditions they leave out.
* **Moulding stress** is a model stress [epsilon/sigma^3]; its value in kPa (2-5 kPa) follows
  from the stress unit of ``riceomm.physical``.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import openmm
import pandas as pd

from ..analysis.contacts import contact_area_summary, contact_areas, coordination_number
from ..analysis.freevolume import free_volume_fraction, void_fraction
from ..analysis.stress import context_stress_zz
from ..effects import Model, Parameter
from ..engine import SimulationBlewUpError, make_simulation, read_state
from ..io import atomic_write_json
from ..model.assembly import BoxTooSmallError, build_system, check_box
# Mould (40 mm x 20 mm) and grain density (0.845 g/cm^3 bulk / (1 - 0.30) void) are the
# physical-unit module's, so both use the same numbers.
from ..physical import GRAIN_DENSITY_G_CM3, MOULD_DIAMETER_MM, MOULD_HEIGHT_MM, sigma_mm_for
from ..kernels import plugin
from ..protocols.compression import RunConfig, get_packing, replication_needed, stack_z
from ..protocols.sweep import load_system
from ..protocols.updaters import rescale_grains
from .params import resolve

#: Mapping parameter 1: height of the loose fill in the ring before moulding [mm].
DEFAULT_FILL_HEIGHT_MM = 30.0
#: Mapping parameter 2: duration of one tau [s] (the default of riceomm.physical.PhysicalScale).
DEFAULT_TAU_S = 0.1


def fill_volume_cm3(fill_height_mm: float = DEFAULT_FILL_HEIGHT_MM) -> float:
    """Volume [cm^3] of the ring filled to ``fill_height_mm``."""
    return np.pi * (MOULD_DIAMETER_MM / 20.0) ** 2 * (fill_height_mm / 10.0)


def initial_free_volume(fill_mass_g: float, fill_height_mm: float = DEFAULT_FILL_HEIGHT_MM,
                        grain_density_g_cm3: float = GRAIN_DENSITY_G_CM3) -> float:
    """Initial free-volume fraction of the model fill for ``fill_mass_g`` grams (see module docstring)."""
    phi = 1.0 - fill_mass_g / (grain_density_g_cm3 * fill_volume_cm3(fill_height_mm))
    if not 0.05 <= phi < 0.95:
        raise ValueError(f"molding: fill_mass_g={fill_mass_g} g in a {MOULD_DIAMETER_MM:g} mm ring filled to "
                         f"{fill_height_mm} mm gives initial free volume {phi:.3f}, outside [0.05, 0.95)")
    return float(phi)


def compression_rate(speed_mm_s: float, tau_s: float = DEFAULT_TAU_S) -> float:
    """Engineering strain rate [1/tau] of a lid moving at ``speed_mm_s`` over the 20 mm mould height."""
    return speed_mm_s * tau_s / MOULD_HEIGHT_MM


#: Version of this test's method; raise it when a change of the code changes its results, so that
#: runs made before get other run ids and are not reused (``riceomm.sweeps.tasks.virtual_task``).
METHOD_VERSION = 2  # 2: the release's rate is RELEASE_RATE (1: the moulding rate)

#: The release's largest cell growth rate [1/tau] (``release_rate``'s default) whatever the moulding
#: speed: at the default tau_s = 0.1 s the lid of the paper's fastest moulding, 10 mm/s. Measured
#: (quick, 20 g, 10 mm/s): 4 x faster leaves +0.02-0.03 void (creep has less time), 16 x +0.08,
#: 64 x tears the packing apart (void 0.51, coordination 3).
RELEASE_RATE = 0.05

#: name -> Parameter (default, unit, meaning, bounds); validated by :func:`riceomm.virtual.params.resolve`.
PARAMS = {
    "fill_mass_g": Parameter(24.0, "g", "cooked rice filled into the 40 mm ring (paper: 20-28 g)", low=0.0, low_open=True),
    "speed_mm_s": Parameter(1.0, "mm/s", "moulding (lid) speed (paper: 0.1-10 mm/s)", low=0.0, low_open=True),
    "fill_height_mm": Parameter(DEFAULT_FILL_HEIGHT_MM, "mm", "mapping: loose fill height in the ring", low=0.0, low_open=True),
    "tau_s": Parameter(DEFAULT_TAU_S, "s", "mapping: duration of one tau", low=0.0, low_open=True),
    "molding_stress": Parameter(2.0, "epsilon/sigma^3", "stress_zz at which the lid stops (paper: 2-5 kPa)", low=0.0, low_open=True),
    "hold_time": Parameter(2.0, "tau", "time at the moulded height (paper: 5 min)", low=0.0),
    "release_rate": Parameter(None, "1/tau", "largest cell growth rate during the release (default: "
                              "RELEASE_RATE = 0.05 /tau, whatever the moulding speed and tau_s)",
                              low=0.0, low_open=True),
    "release_time": Parameter(10.0, "tau", "longest release", low=0.0, low_open=True),
    "release_tolerance": Parameter(0.05, "", "release ends when stress_zz < this x molding_stress", low=0.0, high=1.0),
    "final_relax_time": Parameter(1.0, "tau", "relaxation at the released cell before measuring", low=0.0),
    "image_shifts": Parameter(False, "", "a cell below twice the cut-off as one cell on the pair kernel's image "
                              "shifts where it can (1.6 x cheaper, another test: see above); false: copies "
                              "stacked along z from the start"),
    "max_strain": Parameter(0.7, "", "largest engineering strain of the moulding", low=0.0, high=1.0,
                            low_open=True, high_open=True),
    "n_beads": Parameter(None, "", "beads per grain (default: the system file's, 125)", low=2),
    "water_ratio": Parameter(None, "", "Table 1 grain shape (default: the system file's)"),
    "packing_K": Parameter(RunConfig.packing_K, "epsilon/rad^2", "K of the packing stage (as the compression runs)",
                           low=0.0),
    "packing_epsilon": Parameter(RunConfig.packing_epsilon, "epsilon", "epsilon of the packing stage", low=0.0),
    "relax_time": Parameter(1.0, "tau", "relaxation with the run's parameters before moulding", low=0.0),
    "stress_window": Parameter(0.5, "tau", "moving average of stress_zz for the stop and release criteria", low=0.0, low_open=True),
    "stress_window_strain": Parameter(0.05, "", "... but at most this much moulding strain (fast moulding)", low=0.0, low_open=True),
    "sample_interval": Parameter(50, "steps", "steps between stress samples", low=0.0, low_open=True),
    "rescale_interval": Parameter(10, "steps", "steps between box rescales", low=0.0, low_open=True),
    "seed": Parameter(1, "", "seed of the packing orientations and Langevin noise"),
    "dt": Parameter(None, "tau", "time step of the relaxation, moulding, hold and release (default: the engine's; "
                    "the loose fill is packed at the engine's, so both time steps start from one packing)",
                    low=0.0, low_open=True),
}


def molding_test(params: dict, out_dir, engine, log=print, packing_cache=None, system="quick8",
                 model: Model | None = None, **_) -> list[dict]:
    """Run one moulding of ``model``; writes ``trace.csv``, ``final.npz`` and ``result.json``; returns
    observable rows."""
    model = model or Model()
    p = resolve(PARAMS, params, "molding")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    grain_spec, packing = load_system(system)
    if p["n_beads"] is not None:
        grain_spec = replace(grain_spec, n_beads=int(p["n_beads"]))
    if p["water_ratio"] is not None:
        grain_spec = replace(grain_spec, water_ratio=float(p["water_ratio"]))
    phi0 = initial_free_volume(p["fill_mass_g"], p["fill_height_mm"])
    rate = compression_rate(p["speed_mm_s"], p["tau_s"])
    release_rate = RELEASE_RATE if p["release_rate"] is None else float(p["release_rate"])
    cfg = RunConfig(name=out.name, model=model, seed=p["seed"],
                    grain=grain_spec, packing=replace(packing, free_volume=round(phi0, 6), seed=p["seed"]),
                    engine=engine, packing_K=p["packing_K"], packing_epsilon=p["packing_epsilon"])
    asm, pack_info = get_packing(cfg, packing_cache or out / "packings", log=log)
    cutoff = model.max_cutoff
    nz = replication_needed(asm.box[2], cutoff, p["max_strain"])  # copies that keep twice the cut-off
    mould_engine = engine if p["dt"] is None else replace(engine, dt=float(p["dt"]))
    images, why = False, None
    if nz > 1 and p["image_shifts"]:
        lz_end = asm.box[2] * (1 - p["max_strain"])
        why = f"below one cut-off too (Lz {lz_end:.4g} sigma at max_strain)"
        if lz_end >= cutoff:
            why = "a periodic force is not riceomm's pair kernel"
            try:  # the System alone tells (no Context)
                images = plugin.handles_small_boxes(build_system(
                    asm, cfg.effects(), bonds=mould_engine.bonds, bond_k=mould_engine.bond_k,
                    lj=mould_engine.lj_kernel(), bonded=mould_engine.bonded_kernel()))
            except BoxTooSmallError:  # an OpenMM periodic force and a cell below twice its cut-off already
                images = False
    if why and not images:
        log(f"molding: {nz} copies stacked along z from the start: the cell falls below twice the cut-off "
            f"({cutoff:g} sigma) before max_strain {p['max_strain']:g} and {why}")
    if not images:
        asm = asm.replicated(1, 1, nz)
    effects = cfg.effects()
    sim = make_simulation(asm, effects, mould_engine, p["seed"])
    copies = nz if images else 1  # periodic images stacked for the analysis

    def stacked(x, box):
        """(positions [sigma], box [sigma]) of the ``copies`` periodic images stacked along z."""
        return stack_z(x, box[2], copies), np.asarray(box) * np.array([1.0, 1.0, copies])

    nb, ng = asm.n_beads, asm.n_grains * copies
    v0 = void_fraction(*stacked(asm.positions, asm.box), grain_spec.bond_length)
    ctx = sim.context
    dt = mould_engine.dt
    openmm.LocalEnergyMinimizer.minimize(ctx, 1e-3, 2000)
    sim.step(int(round(p["relax_time"] / dt)))
    box0 = read_state(ctx)["box"]
    # averaging window: stress_window, but at most stress_window_strain of moulding strain, with
    # at least 5 samples in it (fast moulding is sampled more often)
    window = min(p["stress_window"], p["stress_window_strain"] / rate)
    every = max(1, min(p["sample_interval"], int(window / (5 * dt))))
    every = max(1, every // p["rescale_interval"]) * p["rescale_interval"] if every >= p["rescale_interval"] else every
    n_avg = max(1, int(round(window / (every * dt))))
    trace, recent = [], []
    t = [0.0]

    def measure(phase, box):
        st = read_state(ctx, velocities=True)
        x, v = st["positions"], st["velocities"]
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(v))):
            raise SimulationBlewUpError(f"molding blew up in phase {phase!r} at t={t[0]:.3f} tau; try a smaller dt "
                                        f"(dt={dt} tau) or a lower speed")
        s = context_stress_zz(ctx, nb, effects, x, v, box)  # grain_stress's zz, no pair search
        recent.append(s)
        del recent[:-n_avg]
        avg = float(np.mean(recent))
        trace.append({"time [tau]": t[0], "phase": phase, "strain": 1 - box[2] / box0[2], "box_z [sigma]": box[2] * copies,
                      "stress_zz [epsilon/sigma^3]": s, "stress_zz_avg [epsilon/sigma^3]": avg})
        return x, avg

    def advance(n):
        try:
            sim.step(n)
        except openmm.OpenMMException as exc:
            raise SimulationBlewUpError(f"molding blew up at t={t[0]:.3f} tau: {exc}") from None
        t[0] += n * dt

    def set_box(new_box):
        check_box(new_box, cutoff, what="molding cell", factor=1.0 if images else 2.0)
        x = read_state(ctx)["positions"]
        rescale_grains(ctx, x, box_now[0], new_box, nb)
        box_now[0] = np.asarray(new_box, dtype=float)

    box_now = [box0.copy()]
    # 2. moulding at constant lid speed until the moulding stress (or max_strain)
    reached, avg, k = False, 0.0, 0
    t_start = t[0]
    chunk = min(p["rescale_interval"], every)
    while True:
        advance(chunk)
        k += chunk
        strain = min(rate * (t[0] - t_start), p["max_strain"])
        set_box(box0 * np.array([1.0, 1.0, 1.0 - strain]))
        if k % every == 0 or strain >= p["max_strain"]:
            _, avg = measure("molding", box_now[0])
            if avg >= p["molding_stress"] and len(recent) == n_avg:  # a full window: no single spike
                reached = True
                break
            if strain >= p["max_strain"]:
                break
    molding_strain = 1 - box_now[0][2] / box0[2]
    stress_stop = avg
    molding_time = t[0] - t_start
    # 3. hold
    for _ in range(int(round(p["hold_time"] / (every * dt)))):
        advance(every)
        x, avg = measure("hold", box_now[0])
    hold_end_stress = avg
    x = read_state(ctx)["positions"]
    void_molded = void_fraction(*stacked(x, box_now[0]), grain_spec.bond_length)
    # 4. release: the cell grows while the packing pushes, never shrinks
    t_rel, released = t[0], False
    while t[0] - t_rel < p["release_time"]:
        growth = release_rate * every * dt * float(np.clip(avg / p["molding_stress"], 0.0, 1.0))
        if growth > 0:
            set_box(box_now[0] * np.array([1.0, 1.0, 1.0 + growth]))
        advance(every)
        x, avg = measure("release", box_now[0])
        if avg < p["release_tolerance"] * p["molding_stress"] and len(recent) == n_avg:
            released = True
            break
    release_duration, release_end_stress = t[0] - t_rel, avg
    if not released:
        log(f"molding: the release ended at its limit release_time={p['release_time']} tau with "
            f"{release_end_stress / p['molding_stress']:.0%} of the moulding stress on the packing "
            f"(tolerance {p['release_tolerance']:.0%}); reported as released = 0")
    for _ in range(int(round(p["final_relax_time"] / (every * dt)))):
        advance(every)
        x, avg = measure("relax", box_now[0])
    final_strain = 1 - box_now[0][2] / box0[2]
    x, box = stacked(x, box_now[0])
    vf = void_fraction(x, box, grain_spec.bond_length)
    fv = free_volume_fraction(x, box)
    touching = contact_areas(x, box, nb, bond_length=grain_spec.bond_length)  # one row per grain contact
    cn = coordination_number(touching, ng)
    area = contact_area_summary(touching, ng, sigma_mm_for(grain_spec))
    pd.DataFrame(trace).to_csv(out / "trace.csv", index=False)
    np.savez(out / "final.npz", positions=x, box=box, n_beads=nb)
    rows = [
        {"observable": "void_fraction", "value": vf, "unit": "1"},
        {"observable": "free_volume_fraction", "value": fv, "unit": "1"},
        {"observable": "coordination_number", "value": cn, "unit": "1"},
        {"observable": "contact_area_per_pair", "value": area["contact_area_per_pair [mm^2]"], "unit": "mm^2"},
        {"observable": "contact_area_per_grain", "value": area["contact_area_per_grain [mm^2]"], "unit": "mm^2"},
        {"observable": "void_fraction_molded", "value": void_molded, "unit": "1"},
        {"observable": "initial_free_volume", "value": float(pack_info.get("free_volume_measured", np.nan)),
         "unit": "1"},
        {"observable": "initial_void_fraction", "value": v0, "unit": "1"},
        {"observable": "molding_strain", "value": molding_strain, "unit": "1"},
        {"observable": "final_strain", "value": final_strain, "unit": "1"},
        {"observable": "spring_back", "value": molding_strain - final_strain, "unit": "1"},
        {"observable": "molding_stress_reached", "value": stress_stop, "unit": "epsilon/sigma^3"},
        {"observable": "hold_end_stress", "value": hold_end_stress, "unit": "epsilon/sigma^3"},
        {"observable": "release_end_stress", "value": release_end_stress, "unit": "epsilon/sigma^3"},
        {"observable": "stress_reached", "value": float(reached), "unit": "1"},
        {"observable": "released", "value": float(released), "unit": "1"},
        {"observable": "compression_rate", "value": rate, "unit": "1/tau"},
        {"observable": "molding_time", "value": molding_time, "unit": "tau"},
        {"observable": "release_duration", "value": release_duration, "unit": "tau"},
    ]
    atomic_write_json(out / "result.json", {
        "test": "molding", "params": p, "model": model.to_dict(), "effects": model.names(), "system": system, "grain": grain_spec.to_dict(),
        "initial_free_volume_target": phi0, "compression_rate [1/tau]": rate, "release_rate [1/tau]": release_rate,
        "replicate_z": nz, "image_shifts": images, "simulated_grains": asm.n_grains, "n_grains": ng, "box0 [sigma]": (box0 * np.array([1.0, 1.0, copies])).tolist(), "final_box [sigma]": box.tolist(),
        "packing": pack_info, "rows": rows})
    log(f"molding: {p['fill_mass_g']} g, {p['speed_mm_s']} mm/s (rate {rate:.4g}/tau), stress {p['molding_stress']}: "
        f"strain {molding_strain:.3f} -> {final_strain:.3f} after release; void fraction {vf:.3f}, "
        f"free volume {fv:.3f}, coordination {cn:.2f}")
    return rows
