"""Why the constrained model (bonds="constraints") ended in NaN for compressed soft grains (K = 10), and the fix.

The run of ``python -m riceomm protocol sim1 --scale quick --only K=10 --bonds constraints`` is replayed
step by step (same packing, relaxation, box schedule and order of updates as the protocol) with, after
every step:

* ``bond_violation [rel]``: max |d - b| / b over the bonds (the constraint solver's tolerance is 1e-6);
* ``ccma_rate``: the contraction rate of OpenMM's constraint solver at that geometry - the largest
  spectral radius over the grains of 1 - N M^-1, with M the coupling matrix the solver holds (1 on the
  diagonal, 0.5 cos(theta) for two bonds at a bead, theta its angles; inverse cut at 0.02 as in
  OpenMM's ReferenceCCMAAlgorithm) and N the same matrix at the current angles. CCMA iterates the
  residual r <- (1 - N M^-1) r at most 150 times and returns without an error when it has not
  converged: above 1 it diverges;
* energies [epsilon], the largest angle change from theta0 [deg], the smallest angle [deg].

``before``: the solver's matrix is built once from theta0 (the hardness' HarmonicAngleForce: what
OpenMM did before the fix). ``after``: riceomm.engine.ConstraintCouplingRefresh rebuilds it from the
current angles (zero-stiffness ``ConstraintCoupling`` HarmonicAngleForce, Context.reinitialize) when
the estimated rate passes 0.5. At the first step of ``before`` where the rate exceeds 1, the same
positions (plus 1e-3 sigma noise) are handed to ``Context.applyConstraints`` twice: with the matrix of
theta0 and with that of the current angles (solver alone, no dynamics).

Run: ``python benchmarks/constraints_soft.py`` (quick8, K = 10, both modes: 4-9 min on 2 cores, plus
1-2 min for the packing unless ``--cache`` holds it), ``--K 100``, ``--grid 1 1 1`` for one grain
(40 s with its packing cached).

Results (CPU platform, quick8, seed 1, rate 0.2 /tau, dt 0.001 tau, friction 0.5 /tau):

* K = 10, before: the rate climbs with the angles' distance from theta0 (0.39 at step 250, 0.75 at
  1000, 0.89 at 1500; largest angle change 18, 34, 42 degrees) and passes 1 at step 1719 (strain
  0.290, angles 47 degrees off); the bond error leaves the tolerance at 1721 (6e-6), grows ten-fold
  a step (6e-5, 6e-4, 9e-3, 0.41) and is NaN at step 1726. Energies are smooth until step 1724,
  the smallest angle stays at 48 degrees, the Jacobian's smallest eigenvalue at 0.08 (the rigid
  network is far from singular): the solver fails, not the physics. Solver alone at step 1719: bond
  error left 1.0e-3 with the matrix of theta0, 2.4e-7 with that of the current angles.
* K = 10, after: completed (strain 0.499), 28 rebuilds (first at step 351), largest rate 0.77,
  largest bond error 1.0e-6.
* K = 100, before: the same failure later: rate > 1 at step 3002 (strain 0.45), NaN at 3007 (the
  protocol run too: "blew up after step 3000"). After: completed, 10 rebuilds (first at step 2501);
  identical to before, bit for bit, up to the first rebuild. Protocol frames (stress_zz): old and new
  code equal through step 2500, 3e-7 and 9e-5 epsilon/sigma^3 apart at steps 2750 and 3000; the
  seed-to-seed spread (Langevin seeds 1-3, one packing) is 0.02-1.6 epsilon/sigma^3.
* One grain (``--grid 1 1 1``), K = 10: before, rate > 1 and bond error > 1e-5 at step 1685, NaN
  at 1691; after: completed, 41 rebuilds.

A rebuild is a new Context: 0.1 s for one grain, 2-4 s for 8 grains, 32 s for 24 (2 cores, other jobs
running; up to 13 s for 8 under heavy load): it grows with the square of the constraint count
(OpenMM extracts the inverse of M column by column). The quick K = 10 protocol run with the fix
took 65-200 s, as the other jobs on the machine allowed (``python -m riceomm protocol sim1 --scale quick
--only K=10 --bonds constraints``).
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from dataclasses import replace

import numpy as np
import openmm

from riceomm import units
from riceomm.effects import Model
from riceomm.engine import ConstraintCouplingRefresh, EngineSettings, make_simulation, read_state
from riceomm.model.assembly import CONSTRAINT_COUPLING, GrainAssembly, bond_angles
from riceomm.protocols.compression import CompressionSpec, RunConfig, get_packing
from riceomm.protocols.schedule import UniaxialTrueStrain
from riceomm.protocols.sweep import load_system
from riceomm.protocols.updaters import rescale_grains


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--system", default="quick8", help="system file (grain and packing)")
    p.add_argument("--grid", type=int, nargs=3, default=None, metavar=("NX", "NY", "NZ"),
                   help="grains per axis, overriding the system's packing grid")
    p.add_argument("--K", type=float, default=10.0, help="bond-angle stiffness [epsilon/rad^2]")
    p.add_argument("--rate", type=float, default=0.2, help="true compression rate [1/tau] (quick sim1: 0.2)")
    p.add_argument("--max-strain", type=float, default=0.5, help="engineering strain at the end")
    p.add_argument("--dt", type=float, default=0.001, help="time step [tau]")
    p.add_argument("--friction", type=float, default=0.5, help="Langevin friction [1/tau]")
    p.add_argument("--seed", type=int, default=1, help="seed of the Langevin noise")
    p.add_argument("--packing-seed", type=int, default=None, help="seed of the packing (default: the system's)")
    p.add_argument("--mode", choices=("both", "before", "after"), default="both",
                   help="before: solver matrix of theta0 only; after: rebuilt as the grains deform")
    p.add_argument("--platform", default="CPU", choices=("CPU", "Reference"))
    p.add_argument("--threads", type=int, default=None, help="CPU threads (default: all cores)")
    p.add_argument("--cache", default=None, help="packing cache folder (default: a temporary one)")
    p.add_argument("--print-every", type=int, default=250, help="steps between printed rows")
    p.add_argument("--csv", default=None, help="write every step's row to this CSV file (mode column)")
    return p.parse_args(argv)


def config_of(args) -> RunConfig:
    grain, packing = load_system(args.system)
    if args.grid is not None:
        packing = replace(packing, grid=tuple(args.grid))
    if args.packing_seed is not None:
        packing = replace(packing, seed=args.packing_seed)
    steps = math.ceil(-math.log(1 - args.max_strain) / args.rate / args.dt)
    return RunConfig(name=f"K{args.K:g}", model=Model(K=args.K, epsilon=1.0, cutoff=2.5), seed=args.seed,
                     grain=grain, packing=packing,
                     compression=CompressionSpec(compression_rate=args.rate, total_steps=steps,
                                                 output_interval=steps, max_strain=args.max_strain),
                     engine=EngineSettings(bonds="constraints", dt=args.dt, friction=args.friction,
                                           platform=args.platform, threads=args.threads))


def refresher_of(sim):
    return next((r for r in sim.reporters if isinstance(r, ConstraintCouplingRefresh)), None)


def as_before(sim):
    """The Simulation without its ConstraintCouplingRefresh: the solver keeps the matrix of theta0 (the
    ConstraintCoupling force's angles until a rebuild), as OpenMM built it from the hardness before."""
    r = refresher_of(sim)
    sim.reporters.remove(r)
    sim.updaters.remove(r)
    return sim


def thermalized(asm, effects, cfg, before: bool):
    """compression.thermalized_simulation (minimise, relax 1 tau at friction 5, continue), with or without
    the rebuilds."""
    comp = cfg.compression
    relax = make_simulation(asm, effects, cfg.engine, cfg.seed + 104729, friction=comp.relax_friction)
    if before:
        as_before(relax)
    openmm.LocalEnergyMinimizer.minimize(relax.context, 1e-3, 2000)
    relax.step(int(round(comp.relax_time / cfg.engine.dt)))
    st = read_state(relax.context, velocities=True)
    sim = make_simulation(GrainAssembly(asm.grain, st["positions"], st["box"]), effects, cfg.engine, cfg.seed,
                          velocities=st["velocities"])
    return as_before(sim) if before else sim


def smallest_jacobian_eigenvalue(monitor, theta) -> float:
    """Smallest eigenvalue over the grains of N (1 on the diagonal, 0.5 cos(theta)): 0 is a singular
    configuration of the rigid bond network (a flattened rhombic face), where any solver fails."""
    return float(np.linalg.eigvalsh(monitor._matrix(theta)).min())


def solver_alone(sim, pos, box, tolerance, seed):
    """applyConstraints on ``pos`` + 1e-3 sigma noise with the matrix of theta0 and that of the current
    angles: the largest relative bond error left [rel] of each."""
    system = openmm.XmlSerializer.deserialize(openmm.XmlSerializer.serialize(sim.system))
    force = next(f for f in system.getForces() if f.getName() == CONSTRAINT_COUPLING)
    rows = [force.getAngleParameters(n) for n in range(force.getNumAngles())]
    tri = np.array([r[:3] for r in rows], dtype=int)
    theta0 = np.array([r[3].value_in_unit(openmm.unit.radian) for r in rows])
    noisy = pos + np.random.default_rng(seed).normal(0.0, 1e-3, pos.shape)
    out = {}
    for name, theta in (("theta0", theta0), ("current", bond_angles(pos, tri, box))):
        for n, ((i, j, k), t) in enumerate(zip(tri, theta)):
            force.setAngleParameters(n, int(i), int(j), int(k), float(t), 0.0)
        ctx = openmm.Context(system, openmm.VerletIntegrator(0.001), sim.context.getPlatform())
        ctx.setPeriodicBoxVectors(*sim.context.getState().getPeriodicBoxVectors())
        ctx.setPositions(noisy * units.LENGTH)
        ctx.applyConstraints(tolerance)
        x = ctx.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(units.LENGTH)
        out[name] = bond_error(x, sim.bonds, box)
        del ctx
    return out


def bond_error(pos, bonds, box) -> float:
    d = pos[bonds[:, 0]] - pos[bonds[:, 1]]
    d -= box * np.round(d / box)
    err = np.abs(np.sqrt((d * d).sum(1)) - 1.0)
    return float(err.max()) if np.all(np.isfinite(err)) else float("nan")


COLUMNS = ["mode", "step", "strain", "bond_violation [rel]", "ccma_rate", "potential [epsilon]",
           "kinetic [epsilon]", "max_angle_change [deg]", "min_angle [deg]", "rebuilds"]


def compress(cfg, asm, before: bool, args, rows):
    mode = "before" if before else "after"
    t_start = time.perf_counter()
    effects = cfg.effects()
    sim = thermalized(asm, effects, cfg, before)
    ctx, integ = sim.context, sim.integrator
    refresher = refresher_of(sim)
    coupling = next(f for f in sim.system.getForces() if f.getName() == CONSTRAINT_COUPLING)
    monitor = refresher or ConstraintCouplingRefresh(coupling, asm, cfg.engine.constraint_tolerance)
    sim.bonds = asm.bonds()
    theta0 = np.tile(asm.grain.theta0, asm.n_grains)
    box0 = read_state(ctx)["box"]
    sched = UniaxialTrueStrain(tuple(box0), cfg.compression.compression_rate, cfg.compression.poisson_ratio)
    dt, tol = cfg.engine.dt, cfg.engine.constraint_tolerance
    n_end = cfg.compression.total_steps
    first = {"unconverged": None, "rate>1": None, "nan": None}
    worst = {"bond_violation [rel]": 0.0, "ccma_rate": 0.0}
    rebuild_time, solver_check = 0.0, None
    print(f"\n== {mode}: {asm.n_grains} grains, K = {cfg.K:g} epsilon/rad^2, rate "
          f"{cfg.compression.compression_rate:g} /tau, dt {dt:g} tau, friction {cfg.engine.friction:g} /tau, "
          f"{n_end} steps, platform {ctx.getPlatform().getName()}")
    print("   " + " | ".join(COLUMNS[1:]))
    step = 0
    for step in range(1, n_end + 1):
        c = step - 1
        if c % 10 == 0:  # the protocol's order: BoxResize after the steps, then the rebuild check
            if c > 0:
                st = read_state(ctx)
                rescale_grains(ctx, st["positions"], st["box"], sched(c * dt), asm.n_beads)
            if refresher is not None:
                t0 = time.perf_counter()
                if refresher.check(ctx):
                    rebuild_time += time.perf_counter() - t0
        try:
            integ.step(1)
            st = ctx.getState(getPositions=True, getEnergy=True)
        except openmm.OpenMMException as exc:
            first["nan"] = step
            print(f"   step {step}: OpenMM: {str(exc).splitlines()[0][:80]}")
            break
        pos = st.getPositions(asNumpy=True).value_in_unit(units.LENGTH)
        box = np.diag(st.getPeriodicBoxVectors(asNumpy=True).value_in_unit(units.LENGTH))
        pe, ke = st.getPotentialEnergy().value_in_unit(units.ENERGY), st.getKineticEnergy().value_in_unit(units.ENERGY)
        viol = bond_error(pos, sim.bonds, box)
        if not (np.isfinite(viol) and np.isfinite(pe)):
            first["nan"] = step
            print(f"   step {step}: bond error {viol}, potential {pe} epsilon: NaN")
            break
        theta = bond_angles(pos, monitor.triplets, box)
        rate = monitor.rate(theta)
        row = {"mode": mode, "step": step, "strain": 1 - box[2] / box0[2], "bond_violation [rel]": viol,
               "ccma_rate": rate, "potential [epsilon]": pe, "kinetic [epsilon]": ke,
               "max_angle_change [deg]": float(np.degrees(np.abs(theta - theta0).max())),
               "min_angle [deg]": float(np.degrees(theta.min())),
               "rebuilds": refresher.refreshes if refresher else 0}
        rows.append(row)
        for k in worst:
            worst[k] = max(worst[k], row[k])
        if viol > 10 * tol and first["unconverged"] is None:
            first["unconverged"] = step
        if rate > 1 and first["rate>1"] is None:
            first["rate>1"] = step
            if before:
                solver_check = (step, solver_alone(sim, pos, box, tol, args.seed))
        noisy = first["rate>1"] is not None and step - first["rate>1"] < 12
        if step % args.print_every == 0 or viol > 10 * tol or noisy:
            print("   " + " | ".join(_fmt(row[k]) for k in COLUMNS[1:])
                  + f" | lambda_min(N) {smallest_jacobian_eigenvalue(monitor, theta):.4f}")
    wall = time.perf_counter() - t_start
    done = first["nan"] is None and step == n_end
    strain = f"{rows[-1]['strain']:.3f}" if rows else "-"
    print(f"-- {mode}: {'completed' if done else 'FAILED'} at step {step} (strain {strain}); "
          f"first step with rate > 1: {first['rate>1']}; first step with bond error > 10 x tolerance: "
          f"{first['unconverged']}; NaN at step: {first['nan']}")
    print(f"   largest bond error {worst['bond_violation [rel]']:.2e} [rel], largest rate {worst['ccma_rate']:.3f}; "
          f"rebuilds {refresher.refreshes if refresher else 0} ({rebuild_time:.1f} s); wall {wall:.1f} s")
    if solver_check:
        s, res = solver_check
        print(f"   solver alone at step {s} (positions + 1e-3 sigma noise, applyConstraints tol {tol:g}): "
              f"bond error left [rel] with the matrix of theta0 {res['theta0']:.2e}, of the current angles "
              f"{res['current']:.2e}")
    return {"done": done, "positions": pos if done else None, "potential": pe, **first}


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.3e}" if abs(v) < 1e-2 and v != 0 else f"{v:.4g}"
    return str(v)


def main(argv=None):
    args = parse_args(argv)
    cfg = config_of(args)
    with tempfile.TemporaryDirectory() as tmp:
        asm, _ = get_packing(cfg, args.cache or tmp, log=lambda m: print("  ", m))
    rows, results = [], {}
    for mode in (("before", "after") if args.mode == "both" else (args.mode,)):
        results[mode] = compress(cfg, asm, mode == "before", args, rows)
    if args.csv:
        import pandas as pd
        pd.DataFrame(rows, columns=COLUMNS).to_csv(args.csv, index=False)
        print(f"wrote {args.csv}")
    if len(results) == 2 and all(r["done"] for r in results.values()):
        d = np.abs(results["before"]["positions"] - results["after"]["positions"]).max()
        print(f"\nboth completed: largest difference of the final positions {d:.3e} sigma, potential "
              f"{results['before']['potential']:.6f} vs {results['after']['potential']:.6f} epsilon")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
