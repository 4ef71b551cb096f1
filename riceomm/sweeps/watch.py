"""A watch on the Dask cluster's workers, so that a sweep whose workers are gone says so and
recovers or ends, instead of waiting for ever or going on with fewer (observed: a campaign sweep
sat 2 h 20 min with no worker, and another lost one of its two workers for good when the
scheduler restarted it after missed heartbeats and its nanny did not come back)."""

from __future__ import annotations

import time


class WorkerWatch:
    """Call :meth:`check` while runs wait. After ``timeout_s`` [s] with fewer workers than the
    cluster had (or no answer from the scheduler), a cluster the client can scale (a LocalCluster)
    gets the missing workers back, up to ``restarts`` times. With no worker left after that, or on a
    cluster it cannot scale (another machine's scheduler), :meth:`check` returns why the waiting runs
    must be given up; with some workers left, the runs go on with them."""

    def __init__(self, client, timeout_s: float = 600.0, restarts: int = 2, log=print, clock=time.monotonic):
        if not timeout_s > 0:
            raise ValueError(f"--no-worker-timeout {timeout_s}: must be > 0 s")
        self.client, self.timeout_s, self.restarts_left, self.log, self.clock = client, timeout_s, restarts, log, clock
        self.cluster = getattr(client, "cluster", None)
        asked = len(getattr(self.cluster, "worker_spec", None) or {})
        self.workers = max(self.count()[0], asked, 1)  # what a restart brings back
        self.since = None

    def count(self) -> tuple[int, str | None]:
        """(workers the scheduler knows, the error if it did not answer)."""
        try:
            return len(self.client.nthreads()), None
        except Exception as exc:  # the scheduler is gone or unreachable
            return 0, f"{type(exc).__name__}: {exc}"

    def check(self) -> str | None:
        """None while runs can go on; else the reason to give the waiting runs up."""
        n, error = self.count()
        scalable = self.cluster is not None and hasattr(self.cluster, "scale")
        if n >= self.workers or (n and not (scalable and self.restarts_left > 0)):
            self.workers, self.since = max(self.workers, n), None
            return None
        now = self.clock()
        self.since = now if self.since is None else self.since
        waited = now - self.since
        if waited < self.timeout_s:
            return None
        what = (f"{n} of {self.workers} Dask workers" if n else "no Dask worker") + f" for {waited:.0f} s" \
            + (f" ({error})" if error else "")
        if scalable and self.restarts_left > 0:
            self.restarts_left -= 1
            self.log(f"{what}: starting {self.workers - n} worker(s) again")
            self._restart(n)
            self.since = now
            return None
        return what + ("; restarted before, in vain" if scalable else "; the cluster is not this process's to restart")

    def _restart(self, alive: int, wait_s: float = 30.0) -> None:
        """Scale down to the live workers (a SpecCluster drops first the ones the scheduler lost),
        let the cluster forget the lost ones, then scale back up."""
        self.cluster.scale(alive)
        t0 = time.monotonic()
        while len(getattr(self.cluster, "workers", ())) > alive and time.monotonic() - t0 < wait_s:
            time.sleep(0.1)
        self.cluster.scale(self.workers)
