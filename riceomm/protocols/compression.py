"""Uniaxial compression of a grain-filling model under Langevin NVT: the paper's Simulations 1-4.

A run: packing (cached, shared by a sweep) -> the run's own System -> minimisation and a short
relaxation -> compression along z by a box schedule, with a frame (CSV row, trajectory frame,
checkpoint) every ``output_interval`` steps. It stops at the end of the steps, at ``max_strain``
or when the force on the compression face exceeds ``max_force``.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
from dataclasses import dataclass, field, asdict, replace
from pathlib import Path

import numpy as np
import openmm
import pandas as pd

from .. import __version__, units
from ..analysis.contacts import coordination_number, grain_contacts
from ..analysis.stress import grain_stress
from ..effects import Model
from ..effects.base import check_number
from ..engine import EngineSettings, SimulationBlewUpError, make_simulation, read_state
from ..kernels import plugin
from ..io import CsvTable, Hdf5Trajectory, atomic_write_bytes, atomic_write_json, whole_row_up_to
from ..model.assembly import BoxTooSmallError, GrainAssembly, build_system, build_topology
from ..model.grain import GrainSpec, build_grain
from ..platforms import available_platforms
from ..model.packing import PackingSpec
from .integrity import (FolderLock, changed_file, check_writable_folder, frames_problem, quarantine, sha256_bytes,
                        sha256_file)
from .packing import pack
from .progress import Progress
from .schedule import Periodic, UniaxialTrueStrain
from .updaters import BoxResize

STRESS_UNIT = "epsilon/sigma^3"
#: How runs are made (in run.json; a folder of another method is not resumed or reused).
RUN_METHOD = "riceomm-2026.12-thermalized"
#: How packings are built (in the cache key: a packing of an older method is not reused).
PACKING_METHOD = "soft-stage-1-thread"

COLUMNS = [
    "run", "step", "time [tau]", "strain", "true_strain",
    "stress_zz [epsilon/sigma^3]", "stress_xx [epsilon/sigma^3]", "stress_yy [epsilon/sigma^3]",
    "stress_zz_virial [epsilon/sigma^3]", "stress_xx_virial [epsilon/sigma^3]", "stress_yy_virial [epsilon/sigma^3]",
    "force_z [epsilon/sigma]", "box_x [sigma]", "box_y [sigma]", "box_z [sigma]",
    "potential_energy [epsilon]", "kinetic_energy [epsilon]", "kinetic_temperature [epsilon/k_B]", "n_contacts", "coordination_number",
    "K [epsilon/rad^2]", "epsilon [epsilon]", "cutoff [sigma]", "free_volume_target",
    "compression_rate [1/tau]", "model_key",
]


#: When the copies of a packing are stacked along z (CompressionSpec.replicate_when).
REPLICATE_WHEN = ("auto", "never", "needed", "start")


@dataclass(frozen=True)
class CompressionSpec:
    """The compression protocol (reduced units).

    Parameters
    ----------
    compression_rate : float
        True strain rate [1/tau] (paper: 0.0005 ... 0.1; Simulations 1-3: 0.005).
    total_steps : int
        Steps of the compression (paper: 400 000 at rate 0.005).
    output_interval : int
        Steps between frames (paper: 1000).
    rescale_interval : int
        Steps between box rescales; the strain per rescale is rate x dt x rescale_interval.
    poisson_ratio : float
        Lateral true strain per axial true strain (paper: 0.2).
    max_force : float
        Stop when the force on the compression face exceeds this [epsilon/sigma] (paper: 1e9).
    max_strain : float
        Stop at this engineering strain (the measurements go to 0.8).
    replicate_z : int or "auto"
        Copies of the packing stacked along z. "auto": the fewest for which the box stays
        at least twice the cutoff up to the final strain.
    replicate_when : {"auto", "never", "needed", "start"}
        With ``replicate_z="auto"`` (more copies are needed once the box is below twice the
        cutoff): "never" simulates the single packing to the end, its box down to one cutoff
        (riceomm's pair kernel holds image shifts; every frame is still written as the stacked
        copies, exact periodic images, for the analysis); "needed" runs the single packing while
        its box is at least twice the cutoff and stacks the copies, positions and velocities, at
        the last output frame before it is not (from then on the copies are simulated, each with
        its own noise: 54 grains for 27); "start" stacks them before the minimisation; "auto"
        (default) is "never" where every periodic force of the run's System is riceomm's pair
        kernel, else "needed". An integer ``replicate_z`` always stacks at the start.
    relax_time : float
        Relaxation with the run's own parameters before compression [tau].
    relax_friction : float
        Langevin friction of that relaxation [1/tau] (5: the packing reaches the set temperature
        in 1 tau; the compression then runs at the engine's friction).
    """

    compression_rate: float = 0.005
    total_steps: int = 400_000
    output_interval: int = 1000
    rescale_interval: int = 10
    poisson_ratio: float = 0.2
    max_force: float = 1e9
    max_strain: float = 0.8
    replicate_z: object = "auto"
    replicate_when: str = "auto"
    relax_time: float = 1.0
    relax_friction: float = 5.0

    def __post_init__(self):
        check_number("compression_rate", self.compression_rate, low=0.0, low_open=True)
        for name in ("total_steps", "output_interval", "rescale_interval"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"{name}={v!r} steps must be a positive integer")
        if self.output_interval > self.total_steps:
            raise ValueError(f"output_interval={self.output_interval} steps is longer than the run (total_steps="
                             f"{self.total_steps}): only step 0 would be recorded")
        check_number("poisson_ratio", self.poisson_ratio, low=0.0, high=0.5)
        check_number("max_force", self.max_force, low=0.0, low_open=True)
        check_number("max_strain", self.max_strain, low=0.0, high=1.0, low_open=True, high_open=True)
        check_number("relax_time", self.relax_time, low=0.0)
        check_number("relax_friction", self.relax_friction, low=0.0, low_open=True)
        if self.replicate_z != "auto" and (int(self.replicate_z) != self.replicate_z or self.replicate_z < 1):
            raise ValueError(f"replicate_z={self.replicate_z!r} must be 'auto' or a positive integer")
        if self.replicate_when not in REPLICATE_WHEN:
            raise ValueError(f"replicate_when={self.replicate_when!r} must be one of {', '.join(REPLICATE_WHEN)}")


@dataclass
class RunConfig:
    """Everything needed to replay one compression run.

    ``model`` is the physics (base parameters and extra effects); the packing is built with the
    base model at ``packing_K``/``packing_epsilon`` (and the run's cutoff), shared by a sweep, and the
    run's own model acts from the relaxation before the compression on.
    """

    name: str = "run"
    model: Model = field(default_factory=Model)
    seed: int = 1
    grain: GrainSpec = field(default_factory=GrainSpec)
    packing: PackingSpec = field(default_factory=PackingSpec)
    compression: CompressionSpec = field(default_factory=CompressionSpec)
    engine: EngineSettings = field(default_factory=EngineSettings)
    packing_K: float = 100.0
    packing_epsilon: float = 1.0

    def __post_init__(self):
        if not isinstance(self.model, Model):
            raise ValueError(f"RunConfig.model={self.model!r} must be a riceomm Model")
        self.packing_model()  # validates packing_K, packing_epsilon

    @property
    def K(self) -> float:
        return self.model.K

    @property
    def epsilon(self) -> float:
        return self.model.epsilon

    @property
    def cutoff(self) -> float:
        return self.model.cutoff

    def effects(self):
        return self.model.effects()

    def packing_model(self) -> Model:
        return Model(K=self.packing_K, epsilon=self.packing_epsilon, cutoff=self.cutoff, where="packing")

    def packing_effects(self):
        return self.packing_model().effects()

    def to_dict(self) -> dict:
        return {"name": self.name, "method": RUN_METHOD, "model": self.model.to_dict(), "model_key": self.model.key(),
                "seed": self.seed, "grain": self.grain.to_dict(), "packing": self.packing.to_dict(),
                "compression": asdict(self.compression), "engine": self.engine.to_dict(),
                "packing_K": self.packing_K, "packing_epsilon": self.packing_epsilon}

    @classmethod
    def from_dict(cls, d: dict) -> "RunConfig":
        d = dict(d)
        d.pop("model_key", None)
        d.pop("method", None)
        if "model" in d:
            d["model"] = Model.from_dict(d["model"], "run.json model")
        else:  # run.json of riceomm before the Model object
            d["model"] = Model(d.pop("K", None), d.pop("epsilon", None), d.pop("cutoff", None),
                               d.pop("extra_effects", ()), where="run.json")
        d["grain"] = GrainSpec.from_dict(d.get("grain", {}))
        d["packing"] = PackingSpec.from_dict(d.get("packing", {}))
        d["compression"] = CompressionSpec(**d.get("compression", {}))
        d["engine"] = EngineSettings(**d.get("engine", {}))
        return cls(**d)

    def physics_dict(self) -> dict:
        """The part of the config that determines the result (not platform or threads)."""
        d = self.to_dict()
        d["engine"] = self.engine.physics_dict()
        d.pop("name")
        return d

    def packing_key(self) -> str:
        d = {"grain": self.grain.to_dict(), "packing": self.packing.to_dict(), "K": self.packing_K,
             "epsilon": self.packing_epsilon, "cutoff": self.cutoff, "seed": self.packing.seed,
             "method": PACKING_METHOD,
             "effects": [e.to_dict() for e in self.packing_effects()],
             "engine": self.engine.physics_dict()}
        return hashlib.sha1(json.dumps(d, sort_keys=True).encode()).hexdigest()[:12]


def get_packing(config: RunConfig, cache_dir, log=print):
    """Load the run's packing from ``cache_dir`` or build and store it. Returns (assembly, info)."""
    grain = build_grain(config.grain)
    cache_dir = Path(cache_dir)
    cache_dir.mkdir(parents=True, exist_ok=True)
    path = cache_dir / f"packing-{config.packing_key()}.npz"
    if path.exists():
        try:
            z = np.load(path, allow_pickle=False)
            info = json.loads(str(z["info"]))
            return GrainAssembly(grain, z["positions"], z["box"]), info
        except Exception as exc:  # a damaged cache is rebuilt, not used
            path.replace(path.with_name(path.name + ".damaged"))
            log(f"packing cache {path} is unreadable ({type(exc).__name__}); moved to {path.name}.damaged, rebuilding")
    log(f"packing {config.packing.grid} grains to free volume {config.packing.free_volume} "
        f"(packing seed {config.packing.seed})")
    asm, info = pack(grain, config.packing, config.packing_effects(), config.engine, log=log)
    buf = io.BytesIO()
    np.savez(buf, positions=asm.positions, box=asm.box, info=json.dumps(info))
    atomic_write_bytes(path, buf.getvalue())
    return asm, info


def replication_needed(box_z: float, cutoff: float, final_strain: float) -> int:
    """Fewest copies along z for which the box stays >= 2 cutoff up to ``final_strain``."""
    return max(1, math.ceil(2 * cutoff / (box_z * (1 - final_strain)) - 1e-12))


def replication_step(box_z: float, cutoff: float, rate: float, dt: float, output_interval: int) -> int:
    """Last output step at which a box of height ``box_z`` [sigma] (at step 0), shrinking at true
    rate ``rate`` [1/tau], is still at least twice ``cutoff`` [sigma]: where the copies are stacked."""
    t = math.log(box_z / (2 * cutoff)) / rate
    return max(0, int(math.floor(t / dt / output_interval + 1e-9)) * output_interval)


def stack_z(values: np.ndarray, box_z: float, copies: int, shift: bool = True) -> np.ndarray:
    """``copies`` periodic images of an (n, 3) array stacked along z (the order of GrainAssembly.replicated).

    Positions [sigma] are shifted by k * box_z [sigma]; velocities (``shift=False``) are copied."""
    if copies == 1:
        return values
    step = np.array([0.0, 0.0, box_z if shift else 0.0])
    return np.concatenate([values + k * step for k in range(copies)])


def stacked_arrays(state, copies: int = 1):
    """Positions [sigma], velocities [sigma/tau] and box [sigma] of an OpenMM State, as ``copies``
    periodic images of it stacked along z (exact: each image is the same state)."""
    pos = state.getPositions(asNumpy=True).value_in_unit(units.LENGTH)
    vel = state.getVelocities(asNumpy=True).value_in_unit(units.LENGTH / units.TIME)
    box = np.diag(state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(units.LENGTH)).copy()
    return stack_z(pos, box[2], copies), stack_z(vel, box[2], copies, shift=False), box * np.array([1.0, 1.0, copies])


class FrameReporter:
    """Every ``interval`` steps: grain stress, contacts, one CSV row and one trajectory frame."""

    copies = 1  #: z copies a frame stacks from the Context's packing (before run_compression stacks it)

    def __init__(self, interval, config, assembly, schedule, table, traj, start_step=0):
        self.interval, self.config, self.asm = interval, config, assembly
        self.schedule, self.table, self.traj, self.start_step = schedule, table, traj, start_step
        self.effects = config.effects()  # replaced by the Simulation's own (run_compression)
        self.excluded = assembly.excluded_pairs()
        self.context = None
        self.stop_reason = None
        self.frames = 0
        self.last = None

    def describeNextReport(self, simulation):
        r = (simulation.currentStep - self.start_step) % self.interval
        return {"steps": self.interval - r if r else self.interval, "periodic": False,
                "include": ["positions", "velocities", "energy"]}

    def report(self, simulation, state):
        self.write_frame(simulation.currentStep, state)

    def write_frame(self, step, state):
        pos, vel, box = stacked_arrays(state, self.copies)
        # extensive energies scale with the copies: each is the same periodic image
        pe = state.getPotentialEnergy().value_in_unit(units.ENERGY) * self.copies
        ke = state.getKineticEnergy().value_in_unit(units.ENERGY) * self.copies
        if not (np.isfinite(pe) and np.isfinite(ke) and np.all(np.isfinite(pos))):
            raise SimulationBlewUpError(
                f"run {self.config.name!r} blew up at step {step}: potential energy {pe} epsilon, "
                f"kinetic {ke} epsilon. Frames up to the previous output are kept; try a smaller dt "
                f"(dt={self.config.engine.dt} tau) or a slower compression_rate.")
        # The reported stress is computed from exactly what the trajectory stores (float32).
        pos32 = pos.astype(np.float32).astype(float)
        vel32 = vel.astype(np.float32).astype(float)
        box = box.astype(np.float32).astype(float)
        n_constraints = self.context.getSystem().getNumConstraints() * self.copies if self.context else 0
        row = frame_row(self.config, self.asm.n_beads, self.asm.n_grains, pos32, vel32, box, step,
                        self.schedule, self.effects, self.excluded, pe, ke, self.start_step,
                        context=self.context, context_copies=self.copies, dof=3 * len(pos32) - n_constraints)
        self.table.write(row)
        self.traj.write(pos32, vel32, box, row["time [tau]"], pe, ke)
        self.frames += 1
        self.last = row
        if row["force_z [epsilon/sigma]"] > self.config.compression.max_force:
            self.stop_reason = "max_force"


def frame_row(config, n_beads, n_grains, pos, vel, box, step, schedule, effects, excluded, pe, ke,
              start_step=0, context=None, context_copies=1, dof=None) -> dict:
    """One output row: stress (total and virial, every inter-grain effect of the model), force on the
    compression face, contacts, kinetic temperature 2 KE / dof (``dof``: degrees of freedom of the
    stacked frame, default 3 N; less the constraints), parameters."""
    if dof is None:
        dof = 3 * len(pos)
    s = grain_stress(pos, box, n_beads, effects, excluded, vel, context=context, context_copies=context_copies)
    tot, vir = s.total, s.configurational
    contacts = grain_contacts(pos, box, n_beads)
    strain = schedule.engineering_strain(box)
    return {
        "run": config.name, "step": step, "time [tau]": (step - start_step) * config.engine.dt,
        "strain": strain, "true_strain": -math.log(1 - strain),
        "stress_zz [epsilon/sigma^3]": tot[2, 2], "stress_xx [epsilon/sigma^3]": tot[0, 0],
        "stress_yy [epsilon/sigma^3]": tot[1, 1], "stress_zz_virial [epsilon/sigma^3]": vir[2, 2],
        "stress_xx_virial [epsilon/sigma^3]": vir[0, 0], "stress_yy_virial [epsilon/sigma^3]": vir[1, 1],
        "force_z [epsilon/sigma]": tot[2, 2] * box[0] * box[1],
        "box_x [sigma]": box[0], "box_y [sigma]": box[1], "box_z [sigma]": box[2],
        "potential_energy [epsilon]": pe, "kinetic_energy [epsilon]": ke,
        "kinetic_temperature [epsilon/k_B]": 2 * ke / dof if dof else float("nan"),
        "n_contacts": len(contacts), "coordination_number": coordination_number(contacts, n_grains),
        "K [epsilon/rad^2]": config.K, "epsilon [epsilon]": config.epsilon, "cutoff [sigma]": config.cutoff,
        "free_volume_target": config.packing.free_volume,
        "compression_rate [1/tau]": config.compression.compression_rate, "model_key": config.model.key(),
    }


#: Files of a run folder (moved aside together when the run is found damaged).
RUN_FILES = ("run.json", "frames.csv", "trajectory.h5", "trajectory.frames", "checkpoint.chk", "checkpoint.json", "effect_state.npz",
             "system.xml", "excluded_pairs.npy")
#: Columns that must hold numbers in a finished frames table.
NUMERIC = [c for c in COLUMNS if c not in ("run", "model_key")]


def run_compression(config: RunConfig, out_dir, packing_cache=None, log=print, progress=True):
    """Run (or resume, or reuse) one compression into ``out_dir``; returns the frame table (DataFrame).

    The folder is locked while the run writes it (a second process gets a RunBusyError). A finished
    run is reused only if its frames are intact (checksum and content); a resumable one only if its
    checkpoint (checksum) and frames agree; damaged files are moved to ``damaged-<time>/`` and the
    run starts again."""
    out = check_writable_folder(out_dir)
    with FolderLock(out):
        return _run_compression(config, out, packing_cache, log, progress)


def dict_differences(a: dict, b: dict, prefix: str = "") -> list:
    """(dotted key, value in a, value in b) of every leaf where nested dicts a and b differ."""
    out = []
    for k in sorted(set(a) | set(b), key=str):
        x, y = a.get(k), b.get(k)
        if isinstance(x, dict) and isinstance(y, dict):
            out += dict_differences(x, y, f"{prefix}{k}.")
        elif x != y:
            out.append((f"{prefix}{k}", x, y))
    return out


def inspect_run(config: RunConfig, out: Path, log=print):
    """("done", info) for an intact finished run, ("resume", meta) for an intact checkpoint, else
    ("fresh", None), after moving damaged files aside. Another run's folder is a ValueError."""
    run_json, csv_path = out / "run.json", out / "frames.csv"
    ckpt, ckpt_meta = out / "checkpoint.chk", out / "checkpoint.json"
    if not run_json.exists():
        if csv_path.exists() or ckpt.exists():
            quarantine(out, RUN_FILES, "run.json is missing", log)
        return "fresh", None
    try:
        old = json.loads(run_json.read_text())
        old_config = RunConfig.from_dict(old["config"])
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError) as exc:
        quarantine(out, RUN_FILES, f"run.json is unreadable ({type(exc).__name__})", log)
        return "fresh", None
    if old["config"].get("method") != RUN_METHOD:
        raise ValueError(f"output folder {out} holds a run made by another riceomm method "
                         f"({old['config'].get('method') or 'before ' + RUN_METHOD}; now {RUN_METHOD}: packings "
                         "built deterministically, relaxation at relax_friction); choose another output folder")
    if old_config.physics_dict() != config.physics_dict():
        diff = "; ".join(f"{k}: {a!r} in run.json, {b!r} now"
                         for k, a, b in dict_differences(old_config.physics_dict(), config.physics_dict())[:4])
        raise ValueError(f"output folder {out} holds a different run ({diff}); choose another output folder")
    if old.get("status") == "done":
        Hdf5Trajectory.frames_path(out / "trajectory.h5").unlink(missing_ok=True)  # left by a kill at the end
        problem = finished_problem(out, old)
        if problem is None:
            return "done", old
        quarantine(out, RUN_FILES, f"finished run is damaged: {problem}", log)
        return "fresh", None
    if not (ckpt.exists() and ckpt_meta.exists()):
        if csv_path.exists():
            quarantine(out, RUN_FILES, "unfinished run without a checkpoint", log)
        return "fresh", None
    problem, meta = checkpoint_problem(out)
    if problem:
        quarantine(out, RUN_FILES, problem if meta is None else f"cannot resume: {problem}", log)
        return "fresh", None
    return "resume", meta


def finished_problem(out: Path, info: dict, trajectory: bool = True) -> str | None:
    """Why the finished run in ``out`` (its run.json ``info``) is damaged, or None; read only: its
    frames table's content and the checksums run.json holds (``trajectory``: that of trajectory.h5 too)."""
    problem = frames_problem(out / "frames.csv", COLUMNS, info.get("frames"), info.get("last_step"), NUMERIC)
    sums = {k: v for k, v in (info.get("sha256") or {}).items()  # before 2026-12-22: no trajectory sum
            if v and (trajectory or k != "trajectory.h5")}
    bad = changed_file(out, sums) if problem is None else None
    return f"{bad} is missing or was changed after the run finished (checksum)" if bad else problem


def checkpoint_problem(out: Path, trajectory: bool = True):
    """(why the checkpoint of the unfinished run in ``out`` cannot be resumed, or None; its
    checkpoint.json or None where that is unreadable). Read only: checkpoint.chk's checksum, its
    platform, the frames it counts in frames.csv and (``trajectory``) in the raw trajectory frames
    past its ``trajectory_first_frame`` (a parked run resumes without the frames before it)."""
    ckpt, ckpt_meta, csv_path = out / "checkpoint.chk", out / "checkpoint.json", out / "frames.csv"
    try:
        meta = json.loads(ckpt_meta.read_text())
        step, n_frames = int(meta["step"]), int(meta["frames"])
        first = int(meta.get("trajectory_first_frame", 0))
    except (OSError, json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError) as exc:
        return f"checkpoint.json is unreadable ({type(exc).__name__})", None
    if not ckpt.exists():
        return "checkpoint.chk is missing", meta
    if meta.get("sha256") and sha256_file(ckpt) != meta["sha256"]:
        return "checkpoint.chk is damaged (checksum)", meta
    if meta.get("platform", "CPU") not in available_platforms():  # a checkpoint loads on its own platform only
        return (f"checkpoint.json field platform={meta['platform']!r} is not a platform of this machine "
                f"({', '.join(available_platforms())})"), meta
    try:
        with open(csv_path, newline="") as f:  # counted as CsvTable keeps them on resuming
            kept = sum(whole_row_up_to(r, step) for r in csv.DictReader(f))
    except Exception as exc:  # missing or unreadable frames
        return f"frames.csv is missing or unreadable ({type(exc).__name__})", meta
    if kept != n_frames:
        return f"frames.csv holds {kept} of the checkpoint's {n_frames} frames", meta
    if trajectory and n_frames > first:
        return trajectory_problem(out / "trajectory.h5", n_frames - first), meta
    return None, meta


def trajectory_problem(path: Path, n_frames: int) -> str | None:
    """Why the frames of an unfinished run's trajectory cannot be resumed (None: they can). A run
    begun before the raw frames file (2026-12-22) has its frames converted from its HDF5 file."""
    raw = Hdf5Trajectory.frames_path(path)
    if not raw.exists() and path.exists():
        try:
            Hdf5Trajectory.frames_from_hdf5(path, n_frames)
        except Exception as exc:  # a damaged HDF5 file
            raw.unlink(missing_ok=True)
            return f"{path.name} is unreadable ({type(exc).__name__})"
    have = Hdf5Trajectory.frames_on_disk(path)
    if have is None or have < n_frames:
        return f"{raw.name} holds {have or 0} of the checkpoint's {n_frames} frames"
    return None


def _run_compression(config: RunConfig, out: Path, packing_cache, log, progress):
    run_json, csv_path = out / "run.json", out / "frames.csv"
    ckpt, ckpt_meta = out / "checkpoint.chk", out / "checkpoint.json"
    what, found = inspect_run(config, out, log)
    if what == "done":
        log(f"{config.name}: already done, reusing {csv_path}")
        return pd.read_csv(csv_path)

    comp = config.compression
    single, pack_info = get_packing(config, packing_cache or out / "packings", log=log)
    dt = config.engine.dt
    n_end = min(comp.total_steps, math.ceil(-math.log(1 - comp.max_strain) / comp.compression_rate / dt))
    n_end = min(comp.total_steps, math.ceil(n_end / comp.output_interval) * comp.output_interval)
    final_strain = 1 - math.exp(-comp.compression_rate * n_end * dt)
    auto = comp.replicate_z == "auto"
    reach = config.model.max_cutoff  # the largest range of any effect sets the box guard and the copies
    nz = replication_needed(single.box[2], reach, final_strain) if auto else int(comp.replicate_z)
    asm = single.replicated(1, 1, nz)
    strain_limit = 1 - 2 * reach / asm.box[2]
    if final_strain > strain_limit:
        raise BoxTooSmallError(
            f"replicate_z={nz}: the box (Lz0={asm.box[2]:.3f} sigma) falls below twice the largest cutoff "
            f"({2 * reach} sigma) at strain {strain_limit:.3f}, before the protocol's final strain "
            f"{final_strain:.3f}; use replicate_z='auto' or a lower max_strain")
    when = comp.replicate_when
    one_cell = auto and nz > 1 and when != "start"  # the single packing first (to the end on image shifts)
    fits = single.box[2] * (1 - final_strain) >= reach  # one cutoff: the pair kernel's floor
    if one_cell and when == "never" and not fits:
        raise BoxTooSmallError(
            f"replicate_when='never': the single packing's box (Lz0={single.box[2]:.3f} sigma) falls below the "
            f"cutoff ({reach} sigma) before the final strain {final_strain:.3f}; use replicate_when='needed'")

    effects = config.effects()
    resume = what == "resume"
    meta = found if resume else None
    first = int(meta.get("trajectory_first_frame", 0)) if resume else 0  # > 0: resumed from a parked state
    copies = (meta.get("copies", nz) if resume else 1) if one_cell else nz
    if resume:  # a checkpoint loads on the platform that wrote it only (before "auto": CPU)
        engine = config.engine
        if engine.platform == "auto":
            engine = replace(engine, platform=found.get("platform", "CPU"))
        sim = make_simulation(single.replicated(1, 1, copies), effects, engine, config.seed)
        try:
            sim.context.loadCheckpoint(ckpt.read_bytes())
        except openmm.OpenMMException as exc:
            quarantine(out, RUN_FILES, f"checkpoint.chk does not load ({str(exc).splitlines()[0]})", log)
            return _run_compression(config, out, packing_cache, log, progress)
        load_effect_state(effects, out / EFFECT_STATE, sim.context)
        sim.currentStep = meta["step"]
        box0 = np.asarray(meta["box0"])
        log(f"{config.name}: resuming at step {meta['step']} ({meta['frames']} frames kept)")
    else:
        sim = thermalized_simulation(single.replicated(1, 1, copies), effects, config)
        box0 = read_state(sim.context)["box"].astype(np.float32).astype(float)  # as the trajectory stores it
        box0 = box0 * np.array([1.0, 1.0, nz // copies])  # the stacked box (what the frames report)
        meta = {"step": 0, "frames": 0, "box0": box0.tolist(), "copies": copies}
    # image shifts: one cell to the end where every periodic force is riceomm's pair kernel ("auto"
    # otherwise stacks the copies when needed; a run resumed after stacking stays stacked)
    images = one_cell and when != "needed" and copies < nz and fits and plugin.handles_small_boxes(sim.system)
    if one_cell and when == "never" and not images:
        raise BoxTooSmallError(
            f"replicate_when='never': a periodic force of run {config.name!r} is not riceomm's pair kernel "
            f"(lj={config.engine.lj_kernel()!r} or an effect's OpenMM force) and needs a box of twice its "
            "cutoff; use replicate_when='needed' or 'auto'")
    stack_later = one_cell and not images
    schedule = UniaxialTrueStrain(tuple(box0), comp.compression_rate, comp.poisson_ratio)
    stack_step = replication_step(box0[2] / nz, reach, comp.compression_rate, dt,
                                  comp.output_interval) if stack_later else 0
    info = {"config": config.to_dict(), "status": "running", "riceomm_version": __version__,
            "openmm_version": openmm.__version__, "replicate_z": nz, "n_grains": asm.n_grains,
            "n_beads_per_grain": asm.n_beads, "box0 [sigma]": box0.tolist(), "end_step": n_end,
            "final_strain": final_strain, "strain_limit_2cutoff": strain_limit, "packing": pack_info,
            "replicated_at_step": None if images else stack_step,  # None: never stacked
            "trajectory_first_frame": first,  # trajectory.h5 holds the frames from this one on
            "simulated_grains": asm.n_grains * copies // nz, "bonded_kernel": config.engine.bonded_kernel(),
            "lj_kernel": config.engine.lj_kernel(), "integrator_kernel": config.engine.integrator_kernel(),
            "platform": sim.context.getPlatform().getName(),
            "units": "reduced LJ: sigma, epsilon, tau, bead mass; OpenMM: 1 sigma = 1 nm, "
                     "1 epsilon = 1 kJ/mol, 1 mass = 1 Da, 1 tau = 1 ps"}
    atomic_write_json(run_json, info)
    if info["bonded_kernel"] == "native" and config.engine.bonded == "auto":
        why = plugin.unavailable_reason() or f"no C++ kernel for platform {config.engine.platform}"
        log(f"{config.name}: bonded terms on OpenMM's native forces ({why.splitlines()[0]})")
    if info["lj_kernel"] != "plugin" and config.engine.lj == "auto":
        log(f"{config.name}: LJ adhesion on OpenMM's NonbondedForce (riceomm's pair kernel unavailable)")
    atomic_write_bytes(out / "system.xml", openmm.XmlSerializer.serialize(sim.system).encode())
    np.save(out / "excluded_pairs.npy", asm.excluded_pairs())

    table = CsvTable(csv_path, COLUMNS, keep_until_step=meta["step"] if resume else None)
    keep = meta["frames"] - first if resume else 0  # none kept: a new file (a parked run's first resume)
    traj = Hdf5Trajectory(out / "trajectory.h5", build_topology(asm), keep_frames=keep if keep > 0 else None)
    frames = FrameReporter(comp.output_interval, config, asm, schedule, table, traj)
    frames.frames = meta["frames"]
    frames.copies = nz // copies
    frames.effects = effects

    def attach(sim, copies):
        sched = UniaxialTrueStrain(tuple(box0 * np.array([1.0, 1.0, copies / nz])), comp.compression_rate,
                                   comp.poisson_ratio)
        frames.context = sim.context
        sim.reporters[:] = sim.updaters + [BoxResize(Periodic(comp.rescale_interval), sched, dt, asm.n_beads, reach,
                                                     images=images), frames]

    def checkpoint(step):  # the frames it counts are on the disk before it is
        table.sync()
        traj.sync()
        _checkpoint(sim, ckpt, ckpt_meta, step, frames.frames, box0, copies, effects, first)

    if not resume:
        frames.context = sim.context
        frames.write_frame(0, sim.context.getState(getPositions=True, getVelocities=True, getEnergy=True))
        checkpoint(0)
    attach(sim, copies)
    bar = Progress(n_end, config.name, start_step=sim.currentStep) if progress else None
    reason = "end_of_protocol"
    try:
        while sim.currentStep < n_end:
            if stack_later and copies < nz and sim.currentStep >= stack_step:
                sim = stacked_simulation(sim, single.grain, effects, config, nz // copies)
                copies, frames.copies = nz, 1
                attach(sim, copies)
                checkpoint(sim.currentStep)
                atomic_write_bytes(out / "system.xml", openmm.XmlSerializer.serialize(sim.system).encode())
                log(f"{config.name}: stacked {nz} copies along z at step {sim.currentStep} "
                    f"(box z {box0[2] * math.exp(-comp.compression_rate * sim.currentStep * dt):.3f} sigma)")
            start = sim.currentStep
            n = min(comp.output_interval - start % comp.output_interval, n_end - start)
            if stack_later and copies < nz:
                n = min(n, stack_step - start)
            try:
                sim.step(n)
            except openmm.OpenMMException as exc:
                raise SimulationBlewUpError(
                    f"run {config.name!r} blew up after step {start} (strain "
                    f"{1 - math.exp(-comp.compression_rate * start * dt):.3f}): {exc}. Frames and the checkpoint up to step "
                    f"{start} are kept; try a smaller dt (dt={dt} tau) or a slower compression_rate.") from None
            if sim.currentStep % comp.output_interval == 0:
                checkpoint(sim.currentStep)
            if bar:
                last = frames.last or {}
                bar.update(sim.currentStep, f"strain {last.get('strain', 0):.3f}")
            if frames.stop_reason:
                reason = frames.stop_reason
                break
        if sim.currentStep >= n_end and n_end < comp.total_steps:
            reason = "max_strain"
    except BaseException:  # the run's own error stays the one raised
        _close_outputs(table, traj, log)
        raise
    finally:
        if bar:
            bar.close()
    table.close()
    traj.close()
    info.update(status="done", stop_reason=reason, last_step=sim.currentStep, frames=frames.frames,
                simulated_grains=asm.n_grains * copies // nz,  # at the end (after any stacking)
                sha256={"frames.csv": sha256_file(csv_path), "trajectory.h5": sha256_file(out / "trajectory.h5")})
    atomic_write_json(run_json, info)
    traj.discard_frames_file()
    df = pd.read_csv(csv_path)  # frames.last is None when the run resumed at its last step
    log(f"{config.name}: done ({reason}) at step {sim.currentStep}, strain {df['strain'].iloc[-1]:.3f}")
    return df


def _close_outputs(table, traj, log) -> None:
    """Close a stopped run's outputs without hiding why it stopped."""
    table.close()
    try:
        traj.close()
    except OSError as exc:
        log(str(exc))


def thermalized_simulation(assembly, effects, config: RunConfig):
    """The run's Simulation at the set temperature: the packing is minimised with the run's model and
    relaxed for ``relax_time`` at the friction ``relax_friction`` (5 /tau: the kinetic temperature is
    within noise of the set one after 1 tau; at the run's 0.5 /tau it was 0.7 of it), then the run
    continues from that state (positions, velocities, effect state) at its own friction, step 0."""
    comp = config.compression
    relax = make_simulation(assembly, effects, config.engine, config.seed + 104729, friction=comp.relax_friction)
    try:
        openmm.LocalEnergyMinimizer.minimize(relax.context, 1e-3, 2000)
        relax.step(int(round(comp.relax_time / config.engine.dt)))
    except openmm.OpenMMException as exc:
        raise SimulationBlewUpError(f"run {config.name!r} blew up in its relaxation before the compression: "
                                    f"{str(exc).splitlines()[0]}; try a smaller dt (dt={config.engine.dt} tau)") from None
    st = read_state(relax.context, velocities=True, energy=True)
    if not (np.isfinite(st["positions"]).all() and np.isfinite(st["potential"])):
        raise SimulationBlewUpError(f"run {config.name!r} blew up in its relaxation before the compression "
                                    f"(potential energy {st['potential']} epsilon); try a smaller dt "
                                    f"(dt={config.engine.dt} tau)")
    del relax
    return make_simulation(GrainAssembly(assembly.grain, st["positions"], st["box"]), effects, config.engine,
                           config.seed, velocities=st["velocities"])


def stacked_simulation(sim, grain, effects, config: RunConfig, copies: int):
    """A new Simulation of ``copies`` periodic images of ``sim``'s state stacked along z: positions,
    velocities, box and step carry over exactly; the Langevin noise is seeded from the run seed
    and the step, so a resumed run stacks the same way."""
    pos, vel, box = stacked_arrays(sim.context.getState(getPositions=True, getVelocities=True), copies)
    for e in effects:
        e.stack_state(copies, box[2] / copies)
    new = make_simulation(GrainAssembly(grain, pos, box), effects, config.engine,
                          config.seed + 7919 * sim.currentStep, velocities=vel)  # box, positions, velocities
    new.currentStep = sim.currentStep
    return new


#: Per-run file with the state of the model's stateful effects (history), written with each checkpoint.
EFFECT_STATE = "effect_state.npz"


def save_effect_state(effects, path) -> None:
    """Write the state arrays of every stateful effect (``effect<n>.<key>``) atomically to ``path``."""

    arrays = {f"effect{n}.{k}": v for n, e in enumerate(effects) for k, v in e.state_dict().items()}
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def load_effect_state(effects, path, context) -> None:
    """Restore what :func:`save_effect_state` wrote into the effects and their forces in ``context``."""
    stateful = [n for n, e in enumerate(effects) if e.state]
    if not stateful:
        return
    path = Path(path)
    if not path.exists():
        raise ValueError(f"{path} is missing: the run's checkpoint cannot restore the effects' history; "
                         "delete the checkpoint to start the run again")
    try:
        z = dict(np.load(path, allow_pickle=False))
    except Exception as exc:  # a damaged file is named, not reused
        raise ValueError(f"{path} is unreadable ({type(exc).__name__}: {exc}); delete the checkpoint to restart")
    for n in stateful:
        state = {k.split(".", 1)[1]: v for k, v in z.items() if k.startswith(f"effect{n}.")}
        effects[n].load_state(state, context)


def _checkpoint(sim, path, meta_path, step, frames, box0, copies=1, effects=(), first=0):
    if any(e.state for e in effects):
        save_effect_state(effects, path.parent / EFFECT_STATE)
    data = sim.context.createCheckpoint()
    atomic_write_bytes(path, data)
    atomic_write_json(meta_path, {"step": step, "frames": frames, "box0": list(map(float, box0)), "sha256": sha256_bytes(data),
                                  "copies": int(copies), "platform": sim.context.getPlatform().getName(),
                                  "trajectory_first_frame": int(first)})
