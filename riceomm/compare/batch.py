"""Several models' simulations as one batch of the sweep engine.

An evaluation (:func:`riceomm.compare.evaluate.evaluate`) runs its targets one after another, each
target's runs as one batch: a batch of 3 ball runs or 9 pull-offs on 2 workers leaves a worker idle
while the last run finishes, and nothing of the next model starts before. :func:`prefetch` first
collects the runs that the evaluations of several models would make (each evaluation is started with
a :class:`PlanningRunner`, which records a target's runs and stops it there), then runs all of them
in one batch; the evaluations that follow find them done in the catalog (keyed by model, condition
and seed) and only score them.
"""

from __future__ import annotations

from ..effects import Model
from .evaluate import TASK_TARGETS, evaluate


class Planned(Exception):
    """Raised by :class:`PlanningRunner` to stop an evaluation at its first batch of runs."""


class PlanningRunner:
    """A stand-in for :class:`~riceomm.sweeps.runner.TaskRunner` that records the tasks of its first
    ``run`` call and raises :class:`Planned` instead of running them."""

    def __init__(self):
        self.tasks: list[dict] = []

    def run(self, tasks: list[dict], name: str = "tasks") -> list[dict]:
        self.tasks += list(tasks)
        raise Planned(name)


def planned_tasks(model: Model, meas, targets, seeds, out_dir, engine, quick: bool = True, tau_s: float = 0.1,
                  log=print) -> tuple[list[dict], list[str]]:
    """The sweep-engine tasks of ``evaluate(model, meas, targets, ...)`` (one target at a time) and a
    note per target that could not be planned (its evaluation will then run it, or report the error)."""
    runner, notes = PlanningRunner(), []
    for target in targets:
        if target not in TASK_TARGETS:
            continue
        try:
            evaluate(model, meas, [target], seeds, out_dir, engine, quick=quick, tau_s=tau_s,
                     log=lambda *a: None, runner=runner)
        except Planned:
            continue
        except Exception as exc:  # noqa: BLE001 - the evaluation itself meets it again and reports it
            notes.append(f"{target} of {model}: not planned ({type(exc).__name__}: {exc})")
    return runner.tasks, notes


def prefetch(models, meas, targets, seeds, out_dir, engine, runner, quick: bool = True, tau_s: float = 0.1,
             log=print) -> int:
    """Run the simulations of the evaluations of ``models`` as one batch through ``runner``; returns the
    number of distinct runs. Failed runs are left in the catalog as failed: each model's own evaluation
    meets them and reports them as it would without the prefetch."""
    models = list(models)
    tasks, seen = [], set()
    for model in models:
        got, notes = planned_tasks(model, meas, targets, seeds, out_dir, engine, quick, tau_s, log)
        for note in notes:
            log(f"prefetch: {note}")
        for t in got:
            if t["run_id"] not in seen:
                seen.add(t["run_id"])
                tasks.append(t)
    if tasks:
        # the longest first, so that the last runs to finish are short ones (and in the models' order
        # within a kind, so that a packing is built by the first run that needs it)
        order = sorted(range(len(tasks)), key=lambda n: -_expected_cost(tasks[n]))
        runner.run([tasks[n] for n in order], f"{len(models)} models in one batch")
    return len(tasks)


class ModelBatches:
    """:func:`prefetch` with its arguments bound, each model batched once: a model whose runs went in an
    earlier batch is not planned and checked against the catalog again before its evaluation (which
    checks them itself)."""

    def __init__(self, meas, targets, seeds, out_dir, engine, runner, quick: bool = True, tau_s: float = 0.1,
                 log=print):
        self._args = (meas, targets, seeds, out_dir, engine, runner, quick, tau_s, log)
        self._batched: set[str] = set()

    def run(self, models) -> int:
        """Batch the models not batched before (see :func:`prefetch`); returns the number of distinct runs."""
        new = {m.key(): m for m in models if m.key() not in self._batched}
        self._batched.update(new)
        return prefetch(list(new.values()), *self._args) if new else 0


def _expected_cost(task: dict) -> float:
    """A rank of a task's run time (not a time): mouldings, then ball compressions, then the rest."""
    return {"molding": 3.0, "compression": 2.0}.get(task["kind"], 1.0)
