r"""Grain adhesion test (the paper's Table 2): pull one grain off four, after a preload.

The experiment: four cooked grains in two rows by two columns on a paper wiper, a fifth grain
on top of them; a flat plunger presses the top grain with a precompression load (40, 80,
120 mN), then moves up at 1 mm/s; the maximum tensile force is the adhesion force.

The model (reduced units, Langevin NVT at the engine's temperature, the whole ``Model``: its K,
epsilon, cutoff and extra effects):

* **Layout.** Five copies of the grain, each lying flat (major axis along x, smallest extent
  along z). Four form a 2 x 2 layer, side by side at the LJ contact distance ``gap`` between
  bead centres; the fifth lies on top, over the layer's centre and parallel to it (before the
  seed's placement, below), so it rests on all four. The cell is periodic but large: every edge >= 2 cutoff plus the span of the grains
  (and the pull distance along z), so no grain meets an image.
* **Placement (version 3).** A hand never puts the top grain twice at the same spot: each seed
  shifts it by a random offset, uniform in a disc in the x-y plane of radius ``placement_offset``
  times the grain's width (its y extent; 0.3 x 3.5 sigma for the paper's grain), and turns it
  about z by an angle uniform in +-``placement_angle``, from a random stream of its own (the
  seed's, not the Langevin noise's). So the seeds sample the start's variability (which contacts
  form, how many) as well as the thermal noise; before version 3 every seed minimised the same
  layout, and the seeds sampled only the noise around one start (whose preload moved by 5 % with
  a change of floating-point round-off). Both 0: version 2's fixed layout. The same seed gives the
  same placement for every model, so common random numbers still hold. A draw that puts a bead of
  the top grain beyond the layer's x-y extent is drawn again (none at the defaults), and a top
  grain that has left the layer after the preload (pushed off its edge: the layer has no floor
  beside it) fails the run with the placement named; ``result.json`` records the placement.
* **Substrate.** The lowest bead layer of each bottom grain is tethered to its initial position
  (harmonic, ``tether_k``): the grains are glued to the wiper, their upper parts free to deform.
* **Plunger (preload).** A flat one-sided harmonic wall above the top grain, as the plates of
  :mod:`riceomm.virtual.single_grain`, acting on the top grain's beads at a bead radius from its
  face. It comes down at ``approach_speed`` until the load on the contacts (the layer's push on
  the top grain, averaged; it leads the plunger's own force while the grain is driven and equals
  it at rest) reaches ``preload``, then stays where it is for ``hold_time`` (the paper presses to
  the preload and pulls; the hold lets the contacts settle under the load). ``force_hold``: the
  preload held instead as a constant force shared by the top grain's upper bead layer (the wall
  withdrawn: a dead weight). ``servo``: the method before version 2 (approach until the
  plunger's own averaged force reaches the preload: the contacts then carry 10-25 % more), a
  height servo on the plunger force. It cannot hold the force: its step per sample integrates
  the force error far faster than the top grain, an underdamped mass on its contacts (friction
  0.5 /tau), can follow, so it runs a limit cycle at its step clip (force +-30 %, the packing
  driven to 2-3 x the set temperature, more at a higher sampling rate); kept to reproduce those runs.
* **Pull-off.** The plunger's face is glued to the top grain's upper bead layer (each of those
  beads tethered to where it is at the end of the hold, the tethers together of stiffness
  ``pull_k``: the load cell) and rises at ``pull_speed``. The glue starts compressed by the
  plunger's last force, so the force runs continuously from the preload through zero into
  tension (an abrupt release would launch the compressed grain and fake a tensile spike). The pull ends when no bead of the top
  grain is within the cutoff of another grain for ``detached_time``, or after
  ``max_pull_distance`` of travel (``detached`` = 0: the grains draw out into strands - the
  network is soft in tension - rather than come apart).

Observables (model units):

* ``pull_off_force`` [epsilon/sigma]: the maximum tensile force - the net z-force that the other
  grains exert on the top grain through every effect of the model (all its force groups; the
  intra-grain ones sum to zero over a grain), sign such that pulling the grain
  down is positive, averaged over ``smooth_time`` and maximised over the pull; 0 if it is never
  tensile. This is the load-cell force less the top grain's inertia and its Langevin drag
  (N m gamma v, an artefact of the implicit solvent), so a purely repulsive cutoff (2^(1/6))
  gives 0 up to the rare downward push of a repulsive contact.
* ``pull_off_force_spring`` [epsilon/sigma]: the same from the spring (the load cell), less its
  mean in free flight after detachment (the drag tare).
* ``pull_off_displacement`` [sigma]: plunger travel at the maximum, from where the glue is unloaded.
* ``preload_force`` [epsilon/sigma]: the plunger force over the second half of the hold.
* ``contact_pairs_preload`` [1]: bead pairs of the top grain and the layer closer than the contact
  distance (1.1 x 2^(1/6) sigma) at the end of the hold: the real contact area.
* ``detached`` [1]: 1 if the grain came off within ``max_pull_distance``.

``trace.csv`` holds every sample (phase, plunger, anchor, forces and the kinetic temperature
2 KE / dof [epsilon/k_B] of all beads); ``result.json`` also the mean kinetic temperature per phase.

The mapping of the paper's mN to epsilon/sigma is done elsewhere (``riceomm.physical``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import openmm
import pandas as pd
from scipy.spatial import cKDTree

from .. import units
from ..analysis.contacts import CONTACT_DISTANCE
from ..effects import Model, Parameter
from ..engine import SimulationBlewUpError, make_simulation, read_state
from ..io import atomic_write_json
from ..model.assembly import GrainAssembly
from ..model.grain import GrainSpec, build_grain
from .params import resolve
from .single_grain import BEAD_RADIUS

#: Version of this test's method; raise it when a change of the code changes its results, so that
#: runs made before get other run ids and are not reused (``riceomm.sweeps.tasks.virtual_task``).
METHOD_VERSION = 3  # 3: seeded placement of the top grain; 2: the plunger holds its position (1: the height servo)

#: name -> Parameter (default, unit, meaning, bounds); validated by :func:`riceomm.virtual.params.resolve`.
PARAMS = {
    "water_ratio": Parameter(1.4, "", "Table 1 grain shape: 1.2, 1.4 or 1.6"),
    "n_beads": Parameter(125, "", "beads per grain (paper: 125)", low=2),
    "preload": Parameter(20.0, "epsilon/sigma", "plunger force before the pull (paper: 40, 80, 120 mN)", low=0.0, low_open=True),
    "approach_speed": Parameter(0.2, "sigma/tau", "plunger speed down to the preload", low=0.0, low_open=True),
    "hold_time": Parameter(2.0, "tau", "time at the preload (force-controlled)", low=0.0),
    "pull_speed": Parameter(0.1, "sigma/tau", "speed of the pulling anchor (paper: 1 mm/s)", low=0.0, low_open=True),
    "pull_k": Parameter(2000.0, "epsilon/sigma^2", "stiffness of the glue between plunger and top grain (the load cell)", low=0.0, low_open=True),
    "max_pull_distance": Parameter(8.0, "sigma", "plunger travel past its unloaded position after which the pull stops", low=0.0, low_open=True),
    "detached_time": Parameter(1.0, "tau", "time without any contact within the cutoff that ends the pull", low=0.0),
    "gap": Parameter(2 ** (1 / 6), "sigma", "bead-centre distance between neighbouring grains at set-up", low=0.0, low_open=True),
    "wall_k": Parameter(2000.0, "epsilon/sigma^2", "plunger wall stiffness", low=0.0, low_open=True),
    "tether_k": Parameter(1000.0, "epsilon/sigma^2", "substrate tether of the bottom grains' lowest beads", low=0.0, low_open=True),
    "servo": Parameter(False, "", "hold with the height servo of METHOD_VERSION 1 instead of a still plunger "
                       "(a limit cycle at its step clip: force +-30 %, 2-3 x the set temperature)"),
    "servo_k": Parameter(200.0, "epsilon/sigma^2", "servo only: height step per sample = "
                "0.2 x (5-sample mean force - preload) / servo_k, at most 0.01 sigma", low=0.0, low_open=True),
    "force_hold": Parameter(False, "", "hold the preload as a constant force on the top grain's upper bead layer "
                            "(wall withdrawn: a dead weight) instead of a still plunger"),
    "relax_time": Parameter(1.0, "tau", "Langevin relaxation of the set-up before the preload", low=0.0),
    "sample_interval": Parameter(20, "steps", "steps between force samples", low=0.0, low_open=True),
    "smooth_time": Parameter(0.5, "tau", "moving-average window of the force signals", low=0.0),
    "placement_offset": Parameter(0.3, "", "radius of the disc in which each seed shifts the top grain in x-y, "
                                  "a fraction of the grain's width (its y extent; 0: centred)", low=0.0, high=1.0),
    "placement_angle": Parameter(10.0, "degree", "each seed turns the top grain about z by an angle uniform in "
                                 "+- this (0: parallel)", low=0.0, high=90.0),
    "seed": Parameter(1, "", "seed of the Langevin noise and of the top grain's placement"),
}

#: Salt of the placement's random stream, so it is not the Langevin noise's.
PLACEMENT_STREAM = 0x5EED_A5
#: Draws of the placement before it gives up finding one that keeps the top grain over the layer.
PLACEMENT_TRIES = 1000


def placement_draws(seed: int, offset: float, angle_deg: float):
    """Endless (dx, dy) [sigma], angle [rad] of the top grain for ``seed``: uniform in a disc of radius
    ``offset`` [sigma] and in +-``angle_deg`` [degree]; a stream of its own, reproducible."""
    rng = np.random.default_rng([PLACEMENT_STREAM, int(seed) % 2**63])
    while True:
        r = offset * np.sqrt(rng.uniform())
        phi = rng.uniform(0.0, 2 * np.pi)
        yield np.array([r * np.cos(phi), r * np.sin(phi)]), float(np.deg2rad(angle_deg) * rng.uniform(-1.0, 1.0))


def five_grain_layout(grain, gap: float, cutoff: float, pull_room: float, shift=(0.0, 0.0), angle: float = 0.0):
    """Positions [sigma] of the 2 x 2 layer and the top grain (grain by grain, top grain last) and the box.

    ``shift`` (dx, dy) [sigma] and ``angle`` [rad] about z place the top grain off the layer's centre."""
    x0 = grain.positions - grain.positions.mean(axis=0)
    ext = np.ptp(x0, axis=0)
    dx, dy = (ext[0] + gap) / 2, (ext[1] + gap) / 2
    blocks = [x0 + np.array([sx * dx, sy * dy, 0.0]) for sx in (-1, 1) for sy in (-1, 1)]
    c, s = np.cos(angle), np.sin(angle)
    turned = x0 @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # rows rotated by +angle about z
    blocks.append(turned + np.array([shift[0], shift[1], ext[2] + gap]))
    pos = np.concatenate(blocks)
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    margin = 2 * cutoff + 2.0
    box = hi - lo + margin + np.array([0.0, 0.0, pull_room])
    pos = pos - lo + margin / 2  # inside the box, room for the pull above
    return pos, box


def placed_layout(grain, p: dict, cutoff: float, pull_room: float):
    """The seed's placement of the top grain (``p``: the test's resolved parameters) and its layout:
    (positions [sigma], box [sigma], (dx, dy) [sigma], angle [rad], draws). A draw that puts a bead of the
    top grain beyond the layer's x-y extent is drawn again (an experimenter sets the grain on the layer),
    so the placement is uniform over those that keep it there; at the defaults every first draw does."""
    nb = grain.n_beads
    width = float(np.ptp(grain.positions[:, 1]))  # [sigma]
    draws = placement_draws(p["seed"], p["placement_offset"] * width, p["placement_angle"])
    for n in range(1, PLACEMENT_TRIES + 1):
        shift, angle = next(draws)
        pos, box = five_grain_layout(grain, p["gap"], cutoff, pull_room, shift, angle)
        layer, top = pos[:4 * nb, :2], pos[4 * nb:, :2]
        if np.all(top >= layer.min(axis=0)) and np.all(top <= layer.max(axis=0)):
            return pos, box, shift, angle, n
    raise ValueError(f"adhesion: placement_offset {p['placement_offset']} and placement_angle "
                     f"{p['placement_angle']} put the top grain beyond the layer in {PLACEMENT_TRIES} draws "
                     f"(seed {p['seed']}): lower them")


def off_layer(x, top, bottom) -> str | None:
    """None while the top grain (bead indices ``top`` of positions ``x`` [sigma]) rests on the layer
    (``bottom``): its centre over the layer's x-y extent and above the layer's mid-plane (pressed into the
    groove between the rows it stays above it; pushed off an edge it lies beside the layer); else where it is."""
    c_top, c_lay = x[top].mean(axis=0), x[bottom].mean(axis=0)
    lo, hi = x[bottom, :2].min(axis=0) - c_lay[:2], x[bottom, :2].max(axis=0) - c_lay[:2]
    c = c_top - c_lay
    if c[2] >= 0 and np.all(c[:2] >= lo) and np.all(c[:2] <= hi):
        return None
    return (f"its centre at ({c[0]:.2f}, {c[1]:.2f}, {c[2]:.2f}) sigma from the layer's, whose beads span "
            f"x {lo[0]:.2f}..{hi[0]:.2f}, y {lo[1]:.2f}..{hi[1]:.2f}")


def _moving_average(x, n):
    x = np.asarray(x, dtype=float)
    if n <= 1 or len(x) < 2:
        return x
    n = min(n, len(x))
    c = np.cumsum(np.insert(x, 0, 0.0))
    out = (c[n:] - c[:-n]) / n
    return np.concatenate([np.cumsum(x[:n - 1]) / np.arange(1, n), out])  # causal: the start averages less


def adhesion_test(params: dict, out_dir, engine, log=print, model: Model | None = None, **_) -> list[dict]:
    """Run one pull-off test of ``model``; writes ``trace.csv`` and ``result.json`` in ``out_dir``; returns
    observable rows."""
    model = model or Model()
    reach = model.max_cutoff
    p = resolve(PARAMS, params, "adhesion")
    if p["servo"] and p["force_hold"]:
        raise ValueError("adhesion: servo = true and force_hold = true are two ways of holding the preload; choose one")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    grain = build_grain(GrainSpec(water_ratio=p["water_ratio"], n_beads=p["n_beads"]))
    nb = grain.n_beads
    pos, box, shift, angle, draws = placed_layout(grain, p, reach, p["max_pull_distance"] + 4.0)
    placement_hint = (f"; placed {np.hypot(*shift):.2f} sigma off its centre, turned {np.rad2deg(angle):.1f} degree "
                      f"by seed {p['seed']}: lower placement_offset or placement_angle"
                      if p["placement_offset"] > 0 or p["placement_angle"] > 0 else "")
    asm = GrainAssembly(grain, pos, box)
    top = np.arange(4 * nb, 5 * nb)
    bottom = np.arange(4 * nb)
    rb = BEAD_RADIUS

    plunger = openmm.CustomExternalForce("plunger_k*max(0, z - z_plunger + rb)^2")
    plunger.addGlobalParameter("plunger_k", p["wall_k"])
    z_top0 = pos[top, 2].max()
    z_p = z_top0 + rb + 0.3
    plunger.addGlobalParameter("z_plunger", z_p)
    plunger.addGlobalParameter("rb", rb)
    for i in top:
        plunger.addParticle(int(i), [])
    plunger.setForceGroup(7)

    tether = openmm.CustomExternalForce("tether_k*((x-x0)^2 + (y-y0)^2 + (z-z0)^2)")
    tether.addGlobalParameter("tether_k", p["tether_k"])
    for name in ("x0", "y0", "z0"):
        tether.addPerParticleParameter(name)
    for g in range(4):
        idx = np.arange(g * nb, (g + 1) * nb)
        z = pos[idx, 2]
        for i in idx[z < z.min() + 0.25]:
            tether.addParticle(int(i), [float(v) for v in pos[i]])
    tether.setForceGroup(8)

    # The plunger's face glued to the top grain's upper bead layer for the pull: each of those
    # beads is held at its position at the end of the hold, lifted by pull_dz; the stiffness of
    # all of them together is pull_k (the load cell).
    z_rel = pos[top, 2]
    glued = top[z_rel > z_rel.max() - 0.25]
    spring = openmm.CustomExternalForce("0.5*glue_k*((x-gx)^2 + (y-gy)^2 + (z-gz-pull_dz)^2)")
    spring.addGlobalParameter("glue_k", 0.0)
    spring.addGlobalParameter("pull_dz", 0.0)
    for name in ("gx", "gy", "gz"):
        spring.addPerParticleParameter(name)
    for i in glued:
        spring.addParticle(int(i), [0.0, 0.0, 0.0])
    spring.setForceGroup(9)
    apparatus = [plunger, tether, spring]
    if p["force_hold"]:  # the preload as a constant downward force shared by the same top layer (the
        # plunger face under force control, no servo); hold_f [epsilon/sigma] per bead, 0 outside the hold
        press = openmm.CustomExternalForce("hold_f*z")
        press.addGlobalParameter("hold_f", 0.0)
        for i in glued:
            press.addParticle(int(i), [])
        press.setForceGroup(7)
        apparatus.append(press)

    effects = model.effects()
    model_groups = {e.group for e in effects}  # every inter-grain effect counts in the pull-off force
    sim = make_simulation(asm, effects, engine, p["seed"], apparatus=apparatus)
    ctx = sim.context
    dt = engine.dt
    every = p["sample_interval"]
    # kinetic temperature 2 KE / dof [epsilon/k_B] (k_B = 1 in reduced units) of all beads
    mass = np.array([sim.system.getParticleMass(i).value_in_unit(units.MASS) for i in range(asm.n_particles)])
    dof = 3 * asm.n_particles - sim.system.getNumConstraints()
    n_smooth = max(1, int(round(p["smooth_time"] / (every * dt))))
    openmm.LocalEnergyMinimizer.minimize(ctx, 1e-2, 2000)
    sim.step(max(0, int(round(p["relax_time"] / dt))))

    trace = []
    t = [0.0]
    glue_z0 = np.zeros(len(glued))

    def sample(phase, anchor=np.nan):
        try:
            sim.step(every)
        except openmm.OpenMMException as exc:
            raise SimulationBlewUpError(f"adhesion test blew up in phase {phase!r} at t={t[0]:.3f} tau: {exc}") from None
        t[0] += every * dt
        st = ctx.getState(getPositions=True, getForces=True, getVelocities=True, groups=model_groups)
        x = st.getPositions(asNumpy=True)._value
        f = st.getForces(asNumpy=True)._value
        v = st.getVelocities(asNumpy=True)._value
        if not np.all(np.isfinite(x)):
            raise SimulationBlewUpError(f"adhesion test blew up in phase {phase!r} at t={t[0]:.3f} tau")
        zc = x[top, 2].mean()
        zp = ctx.getParameter("z_plunger")
        f_plunger = (2 * ctx.getParameter("plunger_k") * np.clip(x[top, 2] - zp + rb, 0, None).sum()
                     + (ctx.getParameter("hold_f") * len(glued) if p["force_hold"] else 0.0))
        f_contact = -float(f[top, 2].sum())  # tensile positive: the layer pulls the top grain down
        f_spring = (ctx.getParameter("glue_k") * (glue_z0 + ctx.getParameter("pull_dz") - x[glued, 2]).sum()
                    if np.isfinite(anchor) else 0.0)
        row = {"time [tau]": t[0], "phase": phase, "plunger_z [sigma]": zp,
               "plunger_force [epsilon/sigma]": f_plunger, "anchor_z [sigma]": anchor,
               "top_centre_z [sigma]": zc, "spring_force [epsilon/sigma]": f_spring,
               "contact_force [epsilon/sigma]": f_contact,
               "kinetic_temperature [epsilon/k_B]": float(mass @ (v * v).sum(axis=1)) / dof}
        trace.append(row)
        return x, row

    # 1. approach: the plunger comes down from just above the relaxed top grain until the
    #    averaged load on the contacts reaches the preload (servo: the averaged force on the plunger)
    z_p = float(read_state(ctx)["positions"][top, 2].max()) + rb + 0.1
    ctx.setParameter("z_plunger", z_p)
    recent, loads = [], []
    max_approach = (z_p - pos[top, 2].min()) / p["approach_speed"] * 2 + 10.0
    while True:
        z_p -= p["approach_speed"] * every * dt
        ctx.setParameter("z_plunger", z_p)
        x, row = sample("approach")
        recent = (recent + [row["plunger_force [epsilon/sigma]"]])[-5:]
        # the load the contacts carry: the layer's push on the top grain, which leads the plunger's
        # force while the grain is driven down (and equals it at rest, so a still plunger holds it)
        loads = (loads + [-row["contact_force [epsilon/sigma]"]])[-5:]
        # a full 5-sample window (no impact spike), the grain pressed on the layer (not pushed
        # through the solvent)
        if len(recent) == 5 and np.mean(recent if p["servo"] else loads) >= p["preload"] and \
                cKDTree(x[bottom]).query(x[top], k=1, distance_upper_bound=CONTACT_DISTANCE)[0].min() < CONTACT_DISTANCE:
            break
        if t[0] > max_approach:
            where = off_layer(x, top, bottom)  # pushed off the layer's edge: nothing holds it below
            hint = f"; the top grain left the layer ({where}){placement_hint}" if where else ""
            raise SimulationBlewUpError(f"adhesion test: the plunger did not reach the preload {p['preload']} "
                                        f"epsilon/sigma within {max_approach:.1f} tau (force {np.mean(recent):.3g}){hint}")
    # 2. hold: the plunger stays where it reached the preload; or (force_hold) the preload as a
    #    constant force on the top layer with the wall withdrawn; or (servo) version 1's height servo
    n_hold = int(round(p["hold_time"] / (every * dt)))
    hold_forces = []
    if p["force_hold"]:
        ctx.setParameter("plunger_k", 0.0)
        ctx.setParameter("hold_f", p["preload"] / len(glued))
    for _ in range(n_hold):
        _, row = sample("hold")
        recent = (recent + [row["plunger_force [epsilon/sigma]"]])[-5:]
        if p["servo"]:
            err = float(np.mean(recent)) - p["preload"]
            z_p += float(np.clip(0.2 * err / p["servo_k"], -0.01, 0.01))  # short average, gentle steps
            ctx.setParameter("z_plunger", z_p)
        hold_forces.append(row["plunger_force [epsilon/sigma]"])
    if p["force_hold"]:
        ctx.setParameter("hold_f", 0.0)
    preload_force = float(np.mean(hold_forces[len(hold_forces) // 2:])) if hold_forces else float(recent[-1])
    x = read_state(ctx)["positions"]
    where = off_layer(x, top, bottom)
    if where:
        raise SimulationBlewUpError(f"adhesion test: the top grain left the layer under the preload {p['preload']} "
                                    f"epsilon/sigma ({where}){placement_hint}")
    tree_bottom = cKDTree(x[bottom])
    contact_pairs = int(tree_bottom.count_neighbors(cKDTree(x[top]), CONTACT_DISTANCE))

    # 3. pull-off: the plunger face, glued to the top layer, rises at pull_speed
    centre = x[top].mean(axis=0)
    for n, i in enumerate(glued):
        spring.setParticleParameters(n, int(i), [float(v) for v in x[i]])
    spring.updateParametersInContext(ctx)
    glue_z0 = x[glued, 2].copy()
    # the glue takes over the plunger's load: it starts compressed by the last plunger force, so
    # the force goes on continuously from the preload through zero into tension, as on the rheometer
    f_last = float(np.mean(recent)) if recent else 0.0
    dz = -f_last / p["pull_k"]
    ctx.setParameter("glue_k", p["pull_k"] / len(glued))
    ctx.setParameter("pull_dz", dz)
    ctx.setParameter("plunger_k", 0.0)
    ctx.setParameter("z_plunger", 1e6)
    n_detached_needed = max(1, int(round(p["detached_time"] / (every * dt))))
    n_detached = 0
    pull_start = len(trace)
    detached = False
    while dz < p["max_pull_distance"]:
        dz += p["pull_speed"] * every * dt
        ctx.setParameter("pull_dz", dz)
        anchor = centre[2] + dz
        x, _ = sample("pull", anchor)
        d, _ = cKDTree(x[bottom]).query(x[top], k=1, distance_upper_bound=reach)
        n_detached = n_detached + 1 if np.all(~np.isfinite(d)) else 0
        if n_detached >= n_detached_needed:
            detached = True
            break

    df = pd.DataFrame(trace)
    df.to_csv(out / "trace.csv", index=False)
    np.savez(out / "final.npz", positions=x, box=box, top=top)
    pull = df.iloc[pull_start:]
    contact = _moving_average(pull["contact_force [epsilon/sigma]"], n_smooth)
    springf = _moving_average(pull["spring_force [epsilon/sigma]"], n_smooth)
    pull_off = max(0.0, float(np.max(contact))) if len(contact) else np.nan
    tail = pull["spring_force [epsilon/sigma]"].values[-n_detached:] if detached else np.array([])
    tare = float(np.mean(tail)) if len(tail) else 0.0
    pull_off_spring = max(0.0, float(np.max(springf)) - tare) if len(springf) else np.nan
    i_max = int(np.argmax(contact)) if len(contact) else 0
    rows = [
        {"observable": "pull_off_force", "value": pull_off, "unit": "epsilon/sigma"},
        {"observable": "pull_off_force_spring", "value": pull_off_spring, "unit": "epsilon/sigma"},
        {"observable": "pull_off_displacement", "value": float(pull["anchor_z [sigma]"].values[i_max] - centre[2])
         if len(pull) else np.nan, "unit": "sigma"},
        {"observable": "preload_force", "value": preload_force, "unit": "epsilon/sigma"},
        {"observable": "contact_pairs_preload", "value": float(contact_pairs), "unit": "1"},
        {"observable": "detached", "value": float(detached), "unit": "1"},
    ]
    atomic_write_json(out / "result.json", {"test": "adhesion", "params": p, "model": model.to_dict(),
                                            "effects": model.names(), "rows": rows,
                                            "drag_tare [epsilon/sigma]": tare,
                                            "kinetic_temperature_mean [epsilon/k_B]": {
                                                ph: float(g.mean()) for ph, g in
                                                df.groupby("phase", sort=False)["kinetic_temperature [epsilon/k_B]"]},
                                            "n_beads_total": int(asm.n_particles), "box [sigma]": box.tolist(),
                                            "placement": {"dx [sigma]": float(shift[0]), "dy [sigma]": float(shift[1]),
                                                          "angle [degree]": float(np.rad2deg(angle)), "draws": draws,
                                                          "numpy": np.__version__}})
    log(f"adhesion: {model}, preload {p['preload']} -> pull-off "
        f"{pull_off:.3g} epsilon/sigma (spring {pull_off_spring:.3g}), {contact_pairs} contact pairs, "
        f"{'detached' if detached else 'NOT detached'} after {t[0]:.1f} tau; top grain placed "
        f"({shift[0]:+.2f}, {shift[1]:+.2f}) sigma, {np.rad2deg(angle):+.1f} degree")
    return rows
