"""The results catalog of a sweep folder: one SQLite database (``catalog.sqlite``), the single
source of truth for what has run. One row per run: its identity (a hash of everything that
determines the result), parameters, seed, status, times, platform, threads, host, output folder,
summary observables with units, and the sha256 of its result files (so a file damaged after the
run finished is found and the run done again).

Only the sweep driver writes; workers return results. WAL mode, every change in a transaction, so
a driver killed at any moment leaves the catalog consistent (at worst a run marked ``submitted``
that is submitted again).
"""

from __future__ import annotations

import json
import sqlite3
import time
from pathlib import Path

import pandas as pd

STATUSES = ("pending", "submitted", "done", "failed")

SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    run_id TEXT PRIMARY KEY,
    sweep TEXT NOT NULL,
    kind TEXT NOT NULL,
    label TEXT NOT NULL,
    seed INTEGER NOT NULL,
    model_key TEXT NOT NULL,
    params TEXT NOT NULL,
    status TEXT NOT NULL,
    attempts INTEGER NOT NULL DEFAULT 0,
    submitted_at REAL,
    started_at REAL,
    finished_at REAL,
    platform TEXT,
    threads INTEGER,
    host TEXT,
    out_dir TEXT NOT NULL,
    summary TEXT,
    checksums TEXT,
    error TEXT
);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
"""
COLUMNS = ("run_id", "sweep", "kind", "label", "seed", "model_key", "params", "status", "attempts", "submitted_at",
           "started_at", "finished_at", "platform", "threads", "host", "out_dir", "summary", "checksums", "error")
SCHEMA_VERSION = "1"


class CatalogError(ValueError):
    """The catalog file is not a riceomm catalog or is damaged."""


class Catalog:
    """``Catalog(folder)`` opens (or creates) ``folder/catalog.sqlite``."""

    FILE = "catalog.sqlite"

    def __init__(self, folder, create: bool = True):
        self.path = Path(folder) / self.FILE
        if not create and not self.path.exists():
            raise CatalogError(f"{self.path}: no sweep catalog here (run `python -m riceomm sweep PROTOCOL --out "
                               f"{Path(folder)}` first)")
        try:
            self.db = sqlite3.connect(str(self.path), timeout=30, isolation_level=None)
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.executescript(SCHEMA)
            got = self.db.execute("SELECT value FROM meta WHERE key='schema'").fetchone()
            if got is None:
                self.db.execute("INSERT INTO meta VALUES ('schema', ?)", (SCHEMA_VERSION,))
            elif got[0] != SCHEMA_VERSION:
                raise CatalogError(f"{self.path}: catalog schema {got[0]}, this riceomm reads {SCHEMA_VERSION}")
            cols = [r[1] for r in self.db.execute("PRAGMA table_info(runs)")]
            if tuple(cols) != COLUMNS:
                raise CatalogError(f"{self.path}: table runs has columns {cols}, not a riceomm catalog's")
        except sqlite3.DatabaseError as exc:
            raise CatalogError(f"{self.path}: not a readable SQLite catalog ({exc}); move it away to start "
                               "the sweep's catalog again (the run folders are reused where intact)") from None

    def close(self):
        self.db.close()

    # ---- writes (driver only) ---------------------------------------------------------------------
    def add(self, run_id, sweep, kind, label, seed, model_key, params: dict, out_dir) -> None:
        """A run the sweep needs; a row that exists is left as it is (no duplicates)."""
        self.db.execute("INSERT OR IGNORE INTO runs (run_id, sweep, kind, label, seed, model_key, params, status, "
                        "out_dir) VALUES (?, ?, ?, ?, ?, ?, ?, 'pending', ?)",
                        (run_id, sweep, kind, label, int(seed), model_key, json.dumps(params, sort_keys=True),
                         str(out_dir)))

    def mark_submitted(self, run_id) -> None:
        self.db.execute("UPDATE runs SET status='submitted', attempts=attempts+1, submitted_at=?, error=NULL "
                        "WHERE run_id=?", (time.time(), run_id))

    def mark_done(self, run_id, result: dict) -> None:
        self.db.execute("UPDATE runs SET status='done', started_at=?, finished_at=?, platform=?, threads=?, host=?, "
                        "summary=?, checksums=?, error=NULL WHERE run_id=?",
                        (result["started_at"], result["finished_at"], result["platform"], result["threads"],
                         result["host"], json.dumps(result["summary"], sort_keys=True),
                         json.dumps(result["checksums"], sort_keys=True), run_id))

    def mark_failed(self, run_id, error: str, result: dict | None = None) -> None:
        r = result or {}
        self.db.execute("UPDATE runs SET status='failed', error=?, started_at=?, finished_at=?, host=?, platform=?, "
                        "threads=? WHERE run_id=?", (error, r.get("started_at"), r.get("finished_at", time.time()),
                                                    r.get("host"), r.get("platform"), r.get("threads"), run_id))

    def reset(self, run_id, why: str) -> None:
        self.db.execute("UPDATE runs SET status='pending', error=? WHERE run_id=?", (why, run_id))

    # ---- reads ----------------------------------------------------------------------------------
    def rows(self, sweep: str | None = None) -> list[dict]:
        q = "SELECT * FROM runs" + (" WHERE sweep=?" if sweep else "") + " ORDER BY label, seed"
        cur = self.db.execute(q, (sweep,) if sweep else ())
        return [dict(zip(COLUMNS, r)) for r in cur.fetchall()]

    def get(self, run_id) -> dict | None:
        r = self.db.execute("SELECT * FROM runs WHERE run_id=?", (run_id,)).fetchone()
        return dict(zip(COLUMNS, r)) if r else None

    def table(self, sweep: str | None = None) -> pd.DataFrame:
        """Every run as one row (status, times in s since the epoch, wall time [s], the error)."""
        df = pd.DataFrame(self.rows(sweep), columns=list(COLUMNS))
        df["wall_time [s]"] = df["finished_at"] - df["started_at"]
        return df

    def results(self, sweep: str | None = None) -> pd.DataFrame:
        """Finished runs as one tidy table: identity, parameters (columns), seed, and every summary
        observable in long form (``observable``, ``value``, ``unit``)."""
        out = []
        for r in self.rows(sweep):
            if r["status"] != "done":
                continue
            params = json.loads(r["params"])
            for obs in json.loads(r["summary"] or "[]"):
                out.append({"sweep": r["sweep"], "kind": r["kind"], "label": r["label"], "seed": r["seed"],
                            "model_key": r["model_key"], **params, **obs})
        return pd.DataFrame(out)

    def counts(self) -> dict:
        got = dict(self.db.execute("SELECT status, COUNT(*) FROM runs GROUP BY status").fetchall())
        return {s: int(got.get(s, 0)) for s in STATUSES}
