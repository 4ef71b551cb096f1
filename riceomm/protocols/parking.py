"""Park the resumable state of runs in a small folder (a git repository) and bring it back.

A full-size run's trajectory (about 13 MB) is too large for a repository, and a machine's end
takes its run folders with it. What a run needs to go on is small: run.json, frames.csv, the
checkpoint (its state and random-number state) and the effects' state, about 0.3 MB, and the
packings it started from. :func:`park` copies those of every run under a folder (a run folder or a
sweep folder) to ``dest`` with a manifest of checksums; :func:`unpark` checks and restores them.
An unfinished run then resumes from its checkpoint: its frames table is whole, and its trajectory
holds the frames from the resumed one on (``trajectory_first_frame`` in checkpoint.json and
run.json; :func:`riceomm.analysis.run_folder.load_run` aligns the two). A finished run comes back
finished, without its trajectory (run.json says so). A run resumed on another CPU kind is another
realisation from the resumed step on (other rounding, then chaos), as any run there would be.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

from .. import __version__
from ..io import atomic_write_json
from .compression import EFFECT_STATE, RUN_FILES, checkpoint_problem, finished_problem
from .integrity import quarantine, sha256_file

MANIFEST = "parked.json"
NO_CHECKPOINT = "unfinished and no checkpoint yet"
STATE_FILES = ("run.json", "frames.csv", "checkpoint.chk", "checkpoint.json", EFFECT_STATE)


def _runs_under(src: Path) -> list[Path]:
    return sorted(p.parent for p in src.rglob("run.json")
                  if not any(part.startswith("damaged-") for part in p.relative_to(src).parts))


def run_state(run: Path, trajectory: bool = False) -> tuple[str | None, dict]:
    """(why the run folder ``run`` cannot be parked or None, {status, step, frames}); read only
    (``trajectory``: its trajectory checked too, as a run resumed or reused here needs it)."""
    try:
        info = json.loads((run / "run.json").read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        return f"run.json is unreadable ({type(exc).__name__})", {}
    if info.get("status") == "done":
        return (finished_problem(run, info, trajectory),
                {"status": "done", "step": info.get("last_step"), "frames": info.get("frames")})
    if not (run / "checkpoint.json").exists():
        return NO_CHECKPOINT, {}
    problem, meta = checkpoint_problem(run, trajectory)
    meta = meta or {}
    return problem, {"status": "running", "step": meta.get("step"), "frames": meta.get("frames")}


def _copy_state(run: Path, to: Path) -> tuple[str | None, dict]:
    """Copy the state files of run folder ``run`` to ``to`` and check the copies (a run going on
    may write between reading and copying): (problem or None, manifest entry)."""
    problem, state = run_state(run)
    if problem:
        return problem, {}
    names = [n for n in STATE_FILES if (run / n).exists()] if state["status"] == "running" else ["run.json", "frames.csv"]
    shutil.rmtree(to, ignore_errors=True)
    to.mkdir(parents=True)
    for n in names:
        shutil.copy2(run / n, to / n)
    problem, again = run_state(to)
    if problem is None and again != state:
        problem = f"the run moved on while it was copied (step {state['step']} -> {again['step']})"
    if problem:
        shutil.rmtree(to, ignore_errors=True)
        return problem, {}
    return None, {**state, "sha256": {n: sha256_file(to / n) for n in names}}


def _earlier_manifest(dest: Path) -> dict:
    """What ``dest`` holds parked and intact (no runs where it holds nothing readable)."""
    try:
        return read_manifest(dest)
    except ValueError:
        return {"runs": {}}


def park(src, dest, log=print) -> dict:
    """Copy the resumable state of every run under ``src`` and its packings to ``dest`` (replaced
    as a whole, atomically); returns the manifest (also ``dest/parked.json``). A run that cannot be
    parked (no checkpoint yet, damaged files) is listed under ``not_parked`` with the reason."""
    src, dest = Path(src).resolve(), Path(dest).resolve()
    if not src.is_dir():
        raise ValueError(f"{src}: not a folder")
    if dest == src or src in dest.parents or dest in src.parents:
        raise ValueError(f"--to {dest}: must lie outside the folder parked ({src}) and not contain it")
    if dest.exists() and any(dest.iterdir()) and not (dest / MANIFEST).exists():
        raise ValueError(f"--to {dest}: a folder that `park` did not write (no {MANIFEST}); it would be "
                         "replaced as a whole: choose a new or empty folder")
    tmp = dest.with_name(dest.name + ".parking")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    manifest = {"parked_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "riceomm_version": __version__,
                "source": str(src), "runs": {}, "packings": {}, "not_parked": {}}
    earlier = _earlier_manifest(dest)
    for run in _runs_under(src):
        rel = run.relative_to(src).as_posix() or "."
        for attempt in range(2):  # the run writes its checkpoint, then checkpoint.json: copy both again
            problem, state = _copy_state(run, tmp / rel)
            if problem is None or problem == NO_CHECKPOINT:
                break
            time.sleep(1.0)
        if problem is None:
            manifest["runs"][rel] = state
            continue
        if rel in earlier["runs"]:  # what was parked before stays parked
            shutil.rmtree(tmp / rel, ignore_errors=True)
            shutil.copytree(dest / rel, tmp / rel)
            manifest["runs"][rel] = earlier["runs"][rel]
            problem += f"; its state parked at step {earlier['runs'][rel]['step']} is kept"
        manifest["not_parked"][rel] = problem
        log(f"{rel}: not parked ({problem})")
    for pk in sorted(src.rglob("packings/packing-*.npz")):
        rel = pk.relative_to(src).as_posix()
        (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(pk, tmp / rel)
        manifest["packings"][rel] = sha256_file(tmp / rel)
    atomic_write_json(tmp / MANIFEST, manifest)
    if dest.exists():
        old = dest.with_name(dest.name + ".old")
        shutil.rmtree(old, ignore_errors=True)
        dest.rename(old)
        tmp.rename(dest)
        shutil.rmtree(old)
    else:
        tmp.rename(dest)
    done = sum(r["status"] == "done" for r in manifest["runs"].values())
    log(f"parked {len(manifest['runs'])} run(s) ({done} finished, {len(manifest['runs']) - done} to resume), "
        f"{len(manifest['packings'])} packing(s) -> {dest}")
    return manifest


def read_manifest(src: Path) -> dict:
    path = src / MANIFEST
    try:
        manifest = json.loads(path.read_text())
        runs, packings = manifest["runs"], manifest["packings"]
    except FileNotFoundError:
        raise ValueError(f"{path} is missing: {src} is not a folder written by `python -m riceomm park`") from None
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"{path} is unreadable ({type(exc).__name__}: {exc})") from None
    for rel, entry in runs.items():
        for n, want in entry["sha256"].items():
            if not (src / rel / n).exists() or sha256_file(src / rel / n) != want:
                raise ValueError(f"{src / rel / n}: missing or changed since it was parked (checksum in {path}); "
                                 "nothing was restored")
    for rel, want in packings.items():
        if not (src / rel).exists() or sha256_file(src / rel) != want:
            raise ValueError(f"{src / rel}: missing or changed since it was parked (checksum in {path}); "
                             "nothing was restored")
    return manifest


def _further(run: Path, step) -> bool:
    """Whether the run folder ``run`` already holds this run at ``step`` or beyond, intact."""
    if not (run / "run.json").exists():
        return False
    problem, state = run_state(run, trajectory=True)
    return problem is None and (state["status"] == "done" or (state["step"] or 0) >= (step or 0))


def unpark(src, dest, log=print) -> dict:
    """Restore what :func:`park` wrote in ``src`` under ``dest`` (a sweep or run folder, made if
    missing); returns {relative run folder: what was done}. Every checksum is checked before
    anything is restored. A run that ``dest`` already holds at least as far along is kept; one
    that is behind, or damaged, is moved aside (``damaged-<time>/``) and replaced."""
    src, dest = Path(src).resolve(), Path(dest).resolve()
    manifest = read_manifest(src)
    dest.mkdir(parents=True, exist_ok=True)
    for rel in manifest["packings"]:
        if (dest / rel).exists() and sha256_file(dest / rel) != manifest["packings"][rel]:
            raise ValueError(f"{dest / rel} differs from the parked packing {src / rel}, from which the parked "
                             "runs started; nothing was restored (move it away to restore)")
    for rel in manifest["packings"]:
        (dest / rel).parent.mkdir(parents=True, exist_ok=True)
        if not (dest / rel).exists():
            shutil.copy2(src / rel, dest / rel)
    what = {}
    for rel, entry in manifest["runs"].items():
        run = dest / rel
        if _further(run, entry["step"]):
            what[rel] = "kept: this folder's run is as far along or finished"
            log(f"{rel}: {what[rel]}")
            continue
        run.mkdir(parents=True, exist_ok=True)
        quarantine(run, RUN_FILES, f"replaced by the state parked at step {entry['step']} ({src})", log)
        for n in entry["sha256"]:
            shutil.copy2(src / rel / n, run / n)
        frames = int(entry["frames"])
        if entry["status"] == "done":  # finished, its trajectory left behind
            info = json.loads((run / "run.json").read_text())
            info["sha256"] = {"frames.csv": info.get("sha256", {}).get("frames.csv")}
            info["trajectory_first_frame"] = frames
            info["trajectory_left_behind"] = f"parked on {manifest.get('parked_at')} without it"
            atomic_write_json(run / "run.json", info)
        else:
            meta = json.loads((run / "checkpoint.json").read_text())
            meta["trajectory_first_frame"] = frames  # the frames before are in frames.csv only
            atomic_write_json(run / "checkpoint.json", meta)
        what[rel] = f"restored ({entry['status']}, step {entry['step']}, {frames} frames)"
        log(f"{rel}: {what[rel]}")
    for rel, why in manifest.get("not_parked", {}).items():
        log(f"{rel}: was not parked ({why})")
    return what
