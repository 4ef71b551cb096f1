"""A watch on the Dask cluster's workers, so that a sweep whose workers are all gone says so and
recovers or ends, instead of waiting for ever (observed: a campaign sweep sat 2 h 20 min with no
worker and nothing reported)."""

from __future__ import annotations

import time


class WorkerWatch:
    """Call :meth:`check` while runs wait. After ``timeout_s`` [s] with no worker (or no answer from
    the scheduler), a cluster the client can scale (a LocalCluster) gets its workers back, up to
    ``restarts`` times; after that, or on a cluster it cannot scale (another machine's scheduler),
    :meth:`check` returns why the waiting runs must be given up. A worker seen resets the clock."""

    def __init__(self, client, timeout_s: float = 600.0, restarts: int = 2, log=print, clock=time.monotonic):
        if not timeout_s > 0:
            raise ValueError(f"--no-worker-timeout {timeout_s}: must be > 0 s")
        self.client, self.timeout_s, self.restarts_left, self.log, self.clock = client, timeout_s, restarts, log, clock
        asked = len(getattr(getattr(client, "cluster", None), "worker_spec", None) or {})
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
        if n:
            self.workers, self.since = max(self.workers, n), None
            return None
        now = self.clock()
        self.since = now if self.since is None else self.since
        waited = now - self.since
        if waited < self.timeout_s:
            return None
        what = f"no Dask worker for {waited:.0f} s" + (f" ({error})" if error else "")
        cluster = getattr(self.client, "cluster", None)
        if cluster is not None and hasattr(cluster, "scale") and self.restarts_left > 0:
            self.restarts_left -= 1
            self.log(f"{what}: starting {self.workers} worker(s) again")
            cluster.scale(0)  # forget the lost ones, then start new ones
            cluster.scale(self.workers)
            self.since = now
            return None
        return what + ("; restarted before, in vain" if cluster is not None and hasattr(cluster, "scale")
                       else "; the cluster is not this process's to restart")
