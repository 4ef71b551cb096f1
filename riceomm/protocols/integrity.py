"""Run folders that cannot be corrupted silently: a lock per folder, checksums of finished files,
validation of frames before they are reused or resumed, and damaged files moved aside (never
deleted), so that nothing already computed is lost and nothing damaged looks finished."""

from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import time
from pathlib import Path

import pandas as pd


class RunBusyError(ValueError):
    """Another process holds the folder's lock."""


class FolderLock:
    """An exclusive, non-blocking ``flock`` on ``folder/.lock`` for as long as the object lives in a
    ``with`` block; a second holder gets :class:`RunBusyError` naming the folder and the holder's pid.
    The lock dies with its process (SIGKILL included), so a crash never leaves a stale lock."""

    def __init__(self, folder, what: str = "run"):
        self.folder, self.what = Path(folder), what
        self._f = None

    def __enter__(self):
        check_writable_folder(self.folder)
        path = self.folder / ".lock"
        f = open(path, "a+")
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "?"
            f.close()
            raise RunBusyError(f"{self.folder}: another riceomm process (pid {holder}) is writing this {self.what}; "
                               "wait for it to finish or choose another output folder") from None
        f.seek(0)
        f.truncate()
        f.write(str(os.getpid()))
        f.flush()
        self._f = f
        return self

    def __exit__(self, *exc):
        if self._f is not None:
            fcntl.flock(self._f.fileno(), fcntl.LOCK_UN)
            self._f.close()
            self._f = None


def check_writable_folder(folder) -> Path:
    """Create ``folder`` if needed; a path that is a file or a folder that cannot be written is a
    ValueError naming it (not a traceback)."""
    folder = Path(folder)
    for p in [folder, *folder.parents]:
        if p.exists() and not p.is_dir():
            raise ValueError(f"output folder {folder}: {p} is a file, not a folder")
        if p.exists():
            break
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"output folder {folder} cannot be created: {exc.strerror or exc}") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ValueError(f"output folder {folder} is not writable")
    return folder


def changed_file(folder, sums: dict) -> str | None:
    """The first of the files ``sums`` names (name -> sha256) that is missing from ``folder`` or
    no longer has its sum; None if every one matches."""
    for name, sha in sums.items():
        if not (Path(folder) / name).exists() or sha256_file(Path(folder) / name) != sha:
            return name
    return None


def sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def frames_problem(path, columns, n_frames: int | None = None, last_step: int | None = None,
                   numeric=()) -> str | None:
    """What is wrong with a frames table, or None: unreadable, other columns, text or NaN in a numeric
    column, steps not increasing, fewer rows than ``n_frames``, last step not ``last_step``."""
    path = Path(path)
    if not path.exists():
        return f"{path.name} is missing"
    try:
        df = pd.read_csv(path)
    except Exception as exc:  # any parse failure means damaged
        return f"{path.name} is unreadable ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
    if list(df.columns) != list(columns):
        return f"{path.name} has other columns than a run writes"
    for c in numeric:
        col = pd.to_numeric(df[c], errors="coerce")
        if col.isna().any():
            row = int(col.isna().to_numpy().nonzero()[0][0])
            return f"{path.name}: column {c!r} row {row + 2} holds {df[c].iloc[row]!r}, not a number"
    steps = df["step"].to_numpy()
    if len(steps) and not (steps[1:] > steps[:-1]).all():
        return f"{path.name}: steps do not increase"
    if n_frames is not None and len(df) != n_frames:
        return f"{path.name} holds {len(df)} frames, the run wrote {n_frames}"
    if last_step is not None and (not len(df) or int(steps[-1]) != int(last_step)):
        return f"{path.name} ends at step {int(steps[-1]) if len(df) else 'none'}, the run ended at {last_step}"
    return None


def quarantine(folder, names, reason: str, log=print) -> Path | None:
    """Move the files ``names`` of ``folder`` that exist into ``folder/damaged-<time>/`` with a
    README of the reason; returns that folder (None if there was nothing to move)."""
    folder = Path(folder)
    present = [n for n in names if (folder / n).exists()]
    if not present:
        return None
    dest = folder / f"damaged-{time.strftime('%Y%m%d-%H%M%S')}"
    k = 1
    while dest.exists():
        k += 1
        dest = folder / f"damaged-{time.strftime('%Y%m%d-%H%M%S')}-{k}"
    dest.mkdir()
    for n in present:
        shutil.move(str(folder / n), str(dest / n))
    (dest / "README.txt").write_text(f"moved here by riceomm: {reason}\n")
    log(f"{folder}: {reason}; moved {', '.join(present)} to {dest.name}/ and starting the run again")
    return dest
