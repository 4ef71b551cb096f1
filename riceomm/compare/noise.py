r"""Noise along a measured curve: the covariance of its residuals and their whitening.

The points of one stress-strain curve are not independent: a stiffer packing (or specimen) is
stiffer at every strain. Between replicates (simulated seeds, or measured specimens) the deviations
at strains :math:`\varepsilon_i, \varepsilon_j` are modelled as

.. math::

    C_{ij} = s_i s_j \left[\lambda \exp(-|\varepsilon_i - \varepsilon_j| / \ell) + (1 - \lambda)\,\delta_{ij}\right]

with :math:`s_i` the sd at each strain (the sample sds smoothed along the strain: a quadratic fit
of :math:`\log s` in strain, so that a few replicates do not give one point a tiny sd), the correlation length :math:`\ell` (strain units)
and the correlated share :math:`\lambda` chosen by maximum likelihood on a grid (an
Ornstein-Uhlenbeck correlation with a nugget: two parameters, so that three seeds suffice; a sample
covariance of 3 replicates at 10 strains is singular). :math:`\lambda \le` :data:`MAX_SHARE`
bounds the smallest eigenvalue of the correlation, so that a few replicates cannot make the
whitening amplify point-to-point wiggles without limit; the simulated null of the alarm uses the
same estimator, so the bound costs power, never validity. Curves of one observable measured at the
same strains (one protocol: a water-ratio series, say) share one relative scatter
(:func:`pooled_covariances`: their coefficient-of-variation profile and correlation pooled, with
the degrees of freedom of all their specimens; five specimens per curve alone give heavy tails).
The
residual of a curve's mean, :math:`r = \bar y - \bar m`, has covariance
:math:`\Sigma = C_y / n_y + C_m / n_m`; a measured curve given as mean and sd only (no specimens)
contributes :math:`\mathrm{diag}(s_m^2)/n_m`. With :math:`\Sigma = L L^T` the whitened residual
:math:`w = L^{-1} r` has independent unit components under "model = truth", and
:math:`\sum w^2 = r^T \Sigma^{-1} r` is the curve's chi^2.

Units: covariances in the observable's unit squared, strains and lengths dimensionless.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.linalg import solve_triangular
from scipy.special import digamma

#: Correlation lengths [strain] and correlated shares tried by the maximum-likelihood choice.
LENGTHS = np.geomspace(3e-3, 10.0, 13)
SHARES = (0.0, 0.3, 0.6, 0.8, 0.9, 0.95, 0.98)
MAX_SHARE = max(SHARES)
#: Relative jitter added to the diagonal before the Cholesky factorisation.
JITTER = 1e-9


def correlation(strain, length: float, share: float = 1.0) -> np.ndarray:
    """(p, p) correlation share * exp(-|de|/length) + (1 - share) I of the strains ``strain`` (p,)."""
    e = np.asarray(strain, dtype=float)
    return share * np.exp(-np.abs(e[:, None] - e[None, :]) / length) + (1 - share) * np.eye(len(e))


def log_sd_bias(dof) -> float:
    """E[log s] - log sigma of a sample sd s with ``dof`` degrees of freedom (normal data):
    (digamma(dof/2) - log(dof/2)) / 2; -0.64 at 1 dof, -0.14 at 4, 0 at infinity."""
    return 0.5 * float(digamma(dof / 2) - np.log(dof / 2))


def smooth_sd(sd, strain, dof=None) -> np.ndarray:
    """Sample sds (p,) along a curve smoothed: exp of a least-squares polynomial (degree <= 2, at most
    a third of the points) of log sd in strain; zeros stay zero (a deterministic point). Given the
    sds' ``dof``, the fit is corrected by :func:`log_sd_bias` (a mean of log sds is a geometric
    mean, biased low: by a factor 0.53 for sds of two replicates), so the smoothed sd estimates sigma."""
    sd, e = np.asarray(sd, dtype=float), np.asarray(strain, dtype=float)
    live = sd > 0
    deg = min(2, int(live.sum()) // 3)
    if deg < 1:
        return sd
    coef = np.polyfit(e[live], np.log(sd[live]), deg)
    shift = log_sd_bias(dof) if dof else 0.0
    out = np.zeros_like(sd)
    out[live] = np.exp(np.polyval(coef, e[live]) - shift)
    return out


@lru_cache(maxsize=64)
def _grid(strain: tuple):
    """Per (length, share) of the grid: the correlation, its inverse and log-determinant."""
    out = []
    for length in LENGTHS:
        for share in SHARES:
            r = correlation(strain, length, share) + JITTER * np.eye(len(strain))
            sign, logdet = np.linalg.slogdet(r)
            out.append((length, share, r, np.linalg.inv(r), logdet))
    return out


def _fit(dev: np.ndarray, dof: int, strain) -> tuple[np.ndarray, float]:
    """Covariance (p, p) from centred deviations ``dev`` (rows, p) with ``dof`` degrees of freedom."""
    p = dev.shape[1]
    cov = np.zeros((p, p))
    if dof < 1:
        return cov, float("nan")
    s = smooth_sd(np.sqrt((dev ** 2).sum(axis=0) / dof), strain, dof)
    live = s > 0
    if not live.any():
        return cov, float("nan")
    u = dev[:, live] / s[live]
    scatter = u.T @ u  # (q, q)
    e = tuple(np.round(np.asarray(strain, dtype=float)[live], 9))
    best, best_ll = None, -np.inf
    for length, share, r, r_inv, logdet in _grid(e):
        ll = -0.5 * (dof * logdet + float((r_inv * scatter).sum()))
        if ll > best_ll:
            best, best_ll = (length, share, r), ll
    length, share, r = best
    cov[np.ix_(live, live)] = s[live, None] * s[None, live] * r
    return cov, float(length) if share > 0 else float("nan")


def kernel_covariance(x: np.ndarray, strain) -> tuple[np.ndarray, float]:
    """Covariance (p, p) of one replicate of a curve from ``x`` (n replicates, p strains), and the
    correlation length [strain] chosen (NaN: no correlated share); zeros for n < 2 (nothing to estimate)."""
    x = np.asarray(x, dtype=float)
    return _fit(x - x.mean(axis=0), x.shape[0] - 1, strain)


def pooled_covariances(xs: list, strain, levels: list | None = None) -> tuple[list, float]:
    """Covariances of several curves measured at the same ``strain`` (p,), ``xs`` a list of (n_c, p)
    replicate matrices, from one relative scatter: the deviations of every curve divided by its mean
    (a coefficient-of-variation profile and a correlation common to the curves, estimated with
    sum(n_c - 1) degrees of freedom), scaled back by each curve's |mean| or, given, its ``levels``
    (the model's curve: a variance scaled by the measured values would weight low measurements more
    and bias a fit low, as Neyman's chi^2 does). Points with a zero mean fall back to the curve's own
    (absolute) estimate."""
    xs = [np.asarray(x, dtype=float) for x in xs]
    means = [x.mean(axis=0) for x in xs]
    if any(np.any(m == 0) for m in means) or len(xs) < 2:
        return [kernel_covariance(x, strain)[0] for x in xs], float("nan")
    dev = np.concatenate([(x - m) / np.abs(m) for x, m in zip(xs, means)])
    rel, length = _fit(dev, sum(len(x) - 1 for x in xs), strain)
    levels = means if levels is None else [np.asarray(v, dtype=float) for v in levels]
    return [rel * np.abs(m)[:, None] * np.abs(m)[None, :] for m in levels], length


@dataclass
class CurveBlock:
    """One curve of a comparison: its row keys in strain order and the pieces of its covariance."""

    keys: list            # row keys (the residual table's ``row``) per point, strain increasing
    strain: np.ndarray    # (p,) [1]
    cov_sim: np.ndarray   # (p, p) covariance of one simulated replicate [unit^2]
    n_sim: int
    cov_meas: np.ndarray  # (p, p) covariance of one specimen, or diag(sd^2) without specimens [unit^2]
    n_meas: float
    specimens: bool       # cov_meas estimated from specimens (True) or a diagonal of sds (False)
    length_sim: float = float("nan")
    length_meas: float = float("nan")
    observable: str = ""
    x_sim: np.ndarray | None = None   # (n_sim, p) the simulated replicates [unit]
    x_meas: np.ndarray | None = None  # (n_meas, p) the specimens, if given [unit]
    pool_sim: int = -1                # blocks with one pool id share one relative scatter (-1: alone)
    pool_meas: int = -1

    @property
    def level(self) -> np.ndarray:
        """(p,) the model's curve [unit] (the specimens' mean where nothing was simulated): the scale of a
        pooled relative scatter."""
        if self.x_sim is not None and len(self.x_sim):
            return self.x_sim.mean(axis=0)
        return self.x_meas.mean(axis=0) if self.x_meas is not None else np.zeros(len(self.strain))

    @property
    def cov(self) -> np.ndarray:
        """Covariance (p, p) of the residual of the curve's means [unit^2]."""
        return self.covariance()

    def covariance(self, sim_factor: float = 1.0) -> np.ndarray:
        """The residual's covariance (p, p) [unit^2] with ``sim_factor`` times the simulated replicates
        (``np.inf``: the measurement's part alone)."""
        sim = 0.0 if np.isinf(sim_factor) else self.cov_sim / (max(self.n_sim, 1) * sim_factor)
        return sim + self.cov_meas / self.n_meas

    def cholesky(self, sim_factor: float = 1.0) -> np.ndarray:
        c = self.covariance(sim_factor)
        return np.linalg.cholesky(c + JITTER * max(float(np.trace(c)) / len(c), 1e-300) * np.eye(len(c)))


def pool_blocks(blocks: list) -> None:
    """Give curves of one observable at the same strains one relative scatter (see module doc):
    their ``cov_sim`` (where each has >= 2 replicates) and ``cov_meas`` (where each has specimens) are
    replaced by the pooled estimates, and their ``pool_*`` ids set."""
    for side in ("sim", "meas"):
        groups = {}
        for b in blocks:
            x = getattr(b, f"x_{side}")
            if x is not None and len(x) >= 2:
                groups.setdefault((b.observable, tuple(np.round(b.strain, 9))), []).append(b)
        for pool, members in enumerate(g for g in groups.values() if len(g) >= 2):
            covs, length = pooled_covariances([getattr(b, f"x_{side}") for b in members], members[0].strain,
                                              [b.level for b in members])
            for b, c in zip(members, covs):
                setattr(b, f"cov_{side}", c)
                setattr(b, f"length_{side}", length)
                setattr(b, f"pool_{side}", pool)


@dataclass
class NoiseModel:
    """Whitening of a residual table: per-row variances for single values, a :class:`CurveBlock`
    per curve. Built by :func:`riceomm.compare.core.residual_table`; reused to put another model's
    residuals (a candidate's) into the same coordinates, so that their difference is a sensitivity."""

    var: dict = field(default_factory=dict)     # row key -> variance of the residual [unit^2]
    curves: list = field(default_factory=list)  # CurveBlock

    def whiten(self, keys, residual) -> np.ndarray:
        """Whitened residuals (dimensionless) of ``residual`` [unit] at the row ``keys``; NaN where a key
        is unknown to this model or a curve is incomplete."""
        keys = list(keys)
        residual = np.asarray(residual, dtype=float)
        out = np.full(len(keys), np.nan)
        where = {k: i for i, k in enumerate(keys)}
        in_curve = set()
        for b in self.curves:
            idx = [where.get(k) for k in b.keys]
            in_curve.update(b.keys)
            if any(i is None for i in idx) or not np.all(np.isfinite(b.cov)):
                continue
            out[idx] = solve_triangular(b.cholesky(), residual[idx], lower=True)
        for k, i in where.items():
            if k not in in_curve and self.var.get(k, 0) > 0:
                out[i] = residual[i] / np.sqrt(self.var[k])
        return out
