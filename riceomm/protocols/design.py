"""Sweep designs of a protocol's ``[sweep]`` table: the points a sweep runs.

``mode`` (default ``"product"``):

- ``"product"``: every combination of the lists (a grid), ``K = [10, 100]``;
- ``"zip"``: the lists taken together, point i from element i of each (an explicit list);
- ``"lhs"`` / ``"sobol"``: a seeded space-filling design (scipy.stats.qmc) of ``samples`` points over
  ranges ``K = [10, 1000]`` (``[low, high]``; ``log = ["K"]`` samples those in log space),
  ``design_seed`` (default 0). Sobol takes a power of two samples.

``seeds = [1, 2, 3]`` (or ``replicates = 3``: seeds 1..3) repeats every point with each seed.
"""

from __future__ import annotations

import itertools
import math


MODES = ("product", "zip", "lhs", "sobol")


class DesignError(ValueError):
    """A [sweep] table that does not define a design."""


def _number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


class Design:
    """The parsed ``[sweep]`` table of ``where`` (a file name for messages)."""

    def __init__(self, table: dict, where: str):
        if not isinstance(table, dict):
            raise DesignError(f"{where}: [sweep] must be a table, got {table!r}")
        t = dict(table)
        self.where = where
        self.mode = t.pop("mode", "product")
        if self.mode not in MODES:
            raise DesignError(f"{where}: [sweep] mode={self.mode!r} must be one of {', '.join(MODES)}")
        self.samples = t.pop("samples", None)
        self.design_seed = t.pop("design_seed", 0)
        self.log = t.pop("log", [])
        self.seeds = self._seeds(t.pop("seeds", None), t.pop("replicates", None))
        self.params = t
        for k, v in t.items():
            if not isinstance(v, list) or not v:
                raise DesignError(f"{where}: [sweep] {k} = {v!r} must be a non-empty list "
                                  f"(a single value belongs in [run])")
        if self.mode in ("lhs", "sobol"):
            self._check_space()
        elif self.mode == "zip" and len({len(v) for v in t.values()}) > 1:
            raise DesignError(f"{where}: [sweep] zipped lists differ in length "
                              f"({', '.join(f'{k}: {len(v)}' for k, v in t.items())})")
        for opt, val in (("samples", self.samples), ("log", self.log)):
            if self.mode not in ("lhs", "sobol") and val not in (None, []):
                raise DesignError(f"{where}: [sweep] {opt} applies to mode 'lhs' or 'sobol', not {self.mode!r}")

    def _seeds(self, seeds, replicates):
        if seeds is not None and replicates is not None:
            raise DesignError(f"{self.where}: [sweep] give seeds or replicates, not both")
        if replicates is not None:
            if not isinstance(replicates, int) or isinstance(replicates, bool) or replicates < 1:
                raise DesignError(f"{self.where}: [sweep] replicates={replicates!r} must be a positive integer")
            return list(range(1, replicates + 1))
        if seeds is None:
            return None
        if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and not isinstance(s, bool)
                                                               and s >= 0 for s in seeds):
            raise DesignError(f"{self.where}: [sweep] seeds={seeds!r} must be a non-empty list of integers >= 0")
        if len(set(seeds)) != len(seeds):
            raise DesignError(f"{self.where}: [sweep] seeds={seeds!r} repeats a seed")
        return list(seeds)

    def _check_space(self):
        w = self.where
        if not isinstance(self.samples, int) or isinstance(self.samples, bool) or self.samples < 1:
            raise DesignError(f"{w}: [sweep] mode={self.mode!r} needs samples = a positive integer, got {self.samples!r}")
        if self.mode == "sobol" and self.samples & (self.samples - 1):
            raise DesignError(f"{w}: [sweep] mode='sobol' needs samples a power of two, got {self.samples}")
        if not isinstance(self.design_seed, int) or isinstance(self.design_seed, bool):
            raise DesignError(f"{w}: [sweep] design_seed={self.design_seed!r} must be an integer")
        if not isinstance(self.log, list) or any(k not in self.params for k in self.log):
            raise DesignError(f"{w}: [sweep] log={self.log!r} must list swept parameters ({', '.join(self.params)})")
        if not self.params:
            raise DesignError(f"{w}: [sweep] mode={self.mode!r} needs at least one range")
        for k, v in self.params.items():
            if len(v) != 2 or not all(_number(x) for x in v) or not v[0] < v[1]:
                raise DesignError(f"{w}: [sweep] {k} = {v!r} must be a range [low, high] with low < high")
            if k in self.log and v[0] <= 0:
                raise DesignError(f"{w}: [sweep] {k} = {v!r} is sampled in log space and needs low > 0")

    def points(self) -> list[dict]:
        """The sweep points (parameter dicts), without the seeds."""
        keys = list(self.params)
        if not keys:
            return [{}]
        if self.mode == "product":
            return [dict(zip(keys, v)) for v in itertools.product(*self.params.values())]
        if self.mode == "zip":
            return [dict(zip(keys, v)) for v in zip(*self.params.values())]
        from scipy.stats import qmc

        d = len(keys)
        sampler = (qmc.LatinHypercube(d=d, seed=self.design_seed) if self.mode == "lhs"
                   else qmc.Sobol(d=d, scramble=True, seed=self.design_seed))
        u = sampler.random(self.samples)
        out = []
        for row in u:
            p = {}
            for k, x in zip(keys, row):
                lo, hi = map(float, self.params[k])
                p[k] = float(math.exp(math.log(lo) + x * (math.log(hi) - math.log(lo))) if k in self.log
                             else lo + x * (hi - lo))
            out.append(p)
        return out

    def seeded_points(self, default_seed: int) -> list[tuple[dict, int]]:
        """(point, seed) for every point and replicate seed (``default_seed`` where none are given)."""
        seeds = self.seeds or [default_seed]
        return [(p, s) for p in self.points() for s in seeds]


def point_label(point: dict) -> str:
    """A folder-safe name of a sweep point: ``K100_epsilon2`` (``base`` for no swept parameter)."""
    def fmt(v):
        return f"{v:g}" if isinstance(v, (int, float)) and not isinstance(v, bool) else f"{v}"

    label = "_".join(f"{k}{fmt(v)}" for k, v in point.items()) or "base"
    return "".join(c if c.isalnum() or c in "._-+" else "-" for c in label)
