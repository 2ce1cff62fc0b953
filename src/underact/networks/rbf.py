"""Gaussian radial-basis-function network, eq. (11)-(13) of Ghommam & Chemori (2017).

    varpi_i(z) = exp(-|z/s - c_i|^2 / sigma^2),  i = 1..M           (13)
    varpi_bar(z) = [varpi_1, ..., varpi_M, 1]   (the 1 carries the bound delta_G)

``s`` is an input scaling (velocities are an order of magnitude larger than
angles). The paper fixes centres and spread "in the range of the input"
(Remark 4) without values; the default is a grid of 3 levels {-1, 0, 1} per
coordinate of z scaled by (1, 10, 1, 10), sigma = 1 (docs/controller.md).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from ..parts import hook

__all__ = ["RBFNetwork", "grid_centers", "grid_step", "rbf_features_nb", "rbf_weighted_nb",
           "grid_scratch_size", "GAUSS_FLOOR"]


def grid_centers(levels, n: int) -> np.ndarray:
    """All points of the tensor grid ``levels^n``, shape (len(levels)**n, n)."""
    levels = np.asarray(levels, dtype=np.float64).ravel()
    if levels.size == 0 or not np.all(np.isfinite(levels)):
        raise ValueError("rbf levels: need at least one finite level")
    return np.array(list(itertools.product(levels, repeat=n)), dtype=np.float64)


def grid_step(levels) -> float:
    """The step of equally spaced levels (l_k = l_0 + k step to within 4 ulp of the largest
    level), else 0: the condition under which the compiled Gaussians factor per level."""
    lv = np.asarray(levels, dtype=np.float64).ravel()
    if lv.size < 2:
        return 0.0
    step = (lv[-1] - lv[0]) / (lv.size - 1)
    even = lv[0] + step * np.arange(lv.size)
    tol = 4.0 * np.spacing(np.max(np.abs(lv)))
    return float(step) if step != 0.0 and np.all(np.abs(lv - even) <= tol) else 0.0


@dataclass(frozen=True, slots=True)
class RBFNetwork:
    """Gaussian RBF regressor with a bias term (eq. 13).

    Attributes
    ----------
    centers : tuple of tuples
        Centres c_i in scaled coordinates, shape (M, n). M may be 0 (bias only).
    sigma : float
        Spread (> 0).
    input_scale : tuple
        Divisors s applied to z before the Gaussians (> 0 each).
    """

    centers: tuple  # (M, n), scaled coordinates
    sigma: float = 1.0  # spread, same units as the scaled input
    input_scale: tuple = (1.0, 10.0, 1.0, 10.0)  # z is divided by this before (13)
    levels: tuple | None = None  # set when the centres are the tensor grid levels^n

    @property
    def is_grid(self) -> bool:
        """Centres form the grid ``levels^n``: the Gaussians factor per coordinate."""
        return self.levels is not None

    def __post_init__(self) -> None:
        c = np.asarray(self.centers, dtype=np.float64)
        n = len(self.input_scale)
        if c.size and (c.ndim != 2 or c.shape[1] != n):
            raise ValueError(f"rbf centers: expected shape (M, {n}), got {c.shape}")
        if not np.all(np.isfinite(c)):
            raise ValueError("rbf centers: must be finite")
        if not (math.isfinite(self.sigma) and self.sigma > 0):
            raise ValueError(f"rbf sigma: must be finite and > 0, got {self.sigma!r}")
        s = np.asarray(self.input_scale, dtype=np.float64)
        if not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise ValueError(f"rbf input_scale: every entry must be finite and > 0, got {s}")
        if self.levels is not None and not np.array_equal(grid_centers(self.levels, n), c):
            raise ValueError("rbf levels: centers must be the grid levels^n in product order")

    @classmethod
    def grid(cls, n: int = 4, levels=(-1.0, 0.0, 1.0), sigma: float = 1.0,
             input_scale=None) -> RBFNetwork:
        """Centres on the tensor grid ``levels^n`` (the default: 3^4 = 81 nodes)."""
        if input_scale is None:
            input_scale = tuple(1.0 if i % 2 == 0 else 10.0 for i in range(n))
        c = grid_centers(levels, n)
        return cls(centers=tuple(map(tuple, c)), sigma=float(sigma),
                   input_scale=tuple(float(v) for v in input_scale),
                   levels=tuple(float(v) for v in np.asarray(levels, float).ravel()))

    @property
    def n_inputs(self) -> int:
        """n, the number of inputs (the length of ``input_scale``)."""
        return len(self.input_scale)

    @property
    def n_nodes(self) -> int:
        """M, the number of Gaussian nodes (the bias is extra)."""
        return len(self.centers)

    @property
    def n_weights(self) -> int:
        """M + 1: Gaussian nodes plus the bias (length of Theta_hat)."""
        return self.n_nodes + 1

    def centers_array(self) -> np.ndarray:
        """The centres as a float64 array, shape (M, n), in scaled coordinates."""
        return np.asarray(self.centers, dtype=np.float64).reshape(self.n_nodes, self.n_inputs)

    def features(self, z) -> np.ndarray:
        """varpi_bar(z) of eq. (13) with the bias appended, shape (..., M + 1)."""
        z = np.asarray(z, dtype=np.float64)
        zs = z / np.asarray(self.input_scale)
        d2 = np.sum((zs[..., None, :] - self.centers_array()) ** 2, axis=-1)
        phi = np.exp(-d2 / self.sigma**2)
        return np.concatenate([phi, np.ones(z.shape[:-1] + (1,))], axis=-1)

    def packed_levels(self) -> np.ndarray:
        """What the compiled Gaussians read at ``p[o_levels:]``: the grid's levels, then
        their step when they are equally spaced (0 otherwise) and exp(-2 step^2/sigma^2)
        (see :func:`_grid_halves`); empty unless a grid."""
        if not self.is_grid:
            return np.zeros(0)
        lv = np.asarray(self.levels, dtype=np.float64)
        step = grid_step(lv)
        return np.concatenate([lv, [step, math.exp(-2.0 * step * step / self.sigma**2)]])

    def to_dict(self) -> dict:
        """``centers``, ``sigma``, ``input_scale`` and ``levels`` (None unless a grid) as
        lists."""
        return {"centers": [list(c) for c in self.centers], "sigma": self.sigma,
                "input_scale": list(self.input_scale),
                "levels": None if self.levels is None else list(self.levels)}


# exp(x) below -708 is below the smallest normal double (2.2e-308); there glibc's vector exp
# leaves its fast path and calls the scalar exp lane by lane (about 15 times slower per call,
# measured on AVX2), so a Gaussian's exponent is clamped there: e^-708 = 3.3e-308 instead of
# a subnormal number or 0, a difference no sum of features can show.
GAUSS_FLOOR = -708.0


@hook
def _expand(g, g0, i0, i1, nlev, out, off):
    """out[off:off + nlev^(i1-i0)] = the products g[g0 + i nlev + l] over coordinates
    i0..i1-1, in product order (first coordinate most significant)."""
    out[off] = 1.0
    size = 1
    for i in range(i0, i1):
        for a in range(size - 1, -1, -1):  # backwards: out[a] is read before overwritten
            fa = out[off + a]
            base = off + a * nlev
            for lv in range(nlev - 1, -1, -1):
                out[base + lv] = fa * g[g0 + i * nlev + lv]
        size *= nlev
    return size


@hook(inline=True)
def _centre_gauss(z, p, o_scale, o_c, inv_sigma2):
    """exp(-|z/s - c|^2 / sigma^2) for the centre c at p[o_c:o_c + n] (eq. 13), its exponent
    floored at GAUSS_FLOOR."""
    d2 = 0.0
    for j in range(z.shape[0]):
        d = z[j] * p[o_scale + j] - p[o_c + j]
        d2 += d * d
    return math.exp(max(-d2 * inv_sigma2, GAUSS_FLOOR))


@hook(inline=True)
def _grid_halves(z, p, o_scale, o_levels, nlev, inv_sigma2, s, o_g):
    """The Gaussians of grid centres, factored per coordinate (n K exponentials instead of
    K^n): the first n//2 coordinates' products A and the others' B, expanded separately in
    ``s[o_g:]``; returns (off_a, size_a, off_b, size_b). Feature a * size_b + b is
    A[a] B[b] (itertools.product order).

    Equally spaced levels (``p[o_levels + nlev]`` = their step, else 0) take two
    exponentials per coordinate, not one per level: with d_k = z/s - l_k,
    exp(-d_{k+1}^2/sigma^2) = exp(-d_k^2/sigma^2) m_k, m_k = exp((2 d_0 - step) step/sigma^2)
    q2^k and q2 = exp(-2 step^2/sigma^2) (``p[o_levels + nlev + 1]``). This holds while
    the first and the last level's exponents are above GAUSS_FLOOR (then every Gaussian of
    the row is a normal double); a coordinate further out takes one floored exponential per
    level. The product rounds differently from one exponential per level, by about
    (d_0^2 + k |2 d_0 step|)/sigma^2 units in the last place of the Gaussian (its
    exponents are larger than the level's own); tests/networks/test_rbf_weighted.py holds
    it to numpy's Gaussians within 1e-12 relative, as the direct ones."""
    n = z.shape[0]
    step = p[o_levels + nlev]
    q2 = p[o_levels + nlev + 1]
    for i in range(n):
        zs = z[i] * p[o_scale + i]
        o = o_g + i * nlev
        d0 = zs - p[o_levels]
        dl = zs - p[o_levels + nlev - 1]
        e0 = -d0 * d0 * inv_sigma2
        if step != 0.0 and e0 >= GAUSS_FLOOR and -dl * dl * inv_sigma2 >= GAUSS_FLOOR:
            g = math.exp(e0)
            s[o] = g
            m = math.exp((2.0 * d0 - step) * step * inv_sigma2)
            g = g * m
            s[o + 1] = g
            for lv in range(2, nlev):
                m = m * q2
                g = g * m
                s[o + lv] = g
        else:
            for lv in range(nlev):
                d = zs - p[o_levels + lv]
                s[o + lv] = math.exp(max(-d * d * inv_sigma2, GAUSS_FLOOR))
    h = n // 2
    off_a = o_g + n * nlev
    size_a = _expand(s, o_g, 0, h, nlev, s, off_a)
    off_b = off_a + size_a
    size_b = _expand(s, o_g, h, n, nlev, s, off_b)
    return off_a, size_a, off_b, size_b


@hook
def rbf_features_nb(z, p, o_scale, o_levels, nlev, o_centers, n_centers, inv_sigma2, s, o_g):
    """Compiled varpi_bar(z) of eq. (13) into s[0:M + 1] (the bias last); returns M.

    ``p[o_scale:o_scale + n]`` holds 1/input_scale; with grid centres (nlev > 0 levels at
    ``p[o_levels:]``, then their step and ratio: :meth:`RBFNetwork.packed_levels`) the
    Gaussians factor per coordinate (:func:`_grid_halves`, work space
    ``s[o_g:]`` of n K + K^(n//2) + K^(n - n//2) values, :func:`grid_scratch_size`), then the
    features are A (outer) B in itertools.product order (the inner loop is contiguous).
    Otherwise ``p[o_centers:]`` holds the n_centers x n centres row by row. Offsets instead
    of slices: a slice costs a bounds computation on every call.
    """
    n = z.shape[0]
    if nlev > 0:
        off_a, size_a, off_b, size_b = _grid_halves(z, p, o_scale, o_levels, nlev,
                                                    inv_sigma2, s, o_g)
        for a in range(size_a):
            ga = s[off_a + a]
            base = a * size_b
            for b in range(size_b):
                s[base + b] = ga * s[off_b + b]
        size = size_a * size_b
        s[size] = 1.0
        return size
    for i in range(n_centers):
        s[i] = _centre_gauss(z, p, o_scale, o_centers + i * n, inv_sigma2)
    s[n_centers] = 1.0
    return n_centers


@hook(inline=True)
def rbf_weighted_nb(z, p, o_scale, o_levels, nlev, o_centers, n_centers, inv_sigma2, s, o_g,
                    w, c_f, c_w, dw):
    """Theta_hat^T varpi_bar(z) (eq. 12, w = Theta_hat, the bias last) and, in the same pass,
    dw[i] = c_f varpi_bar_i + c_w w[i] (the adaptive law of eq. 55 with c_f = gamma times
    its drive, c_w = -gamma times the leak); the features are never stored.

    The same features as :func:`rbf_features_nb` (the same arguments, and ``s[o_g:]`` as
    work space of grid centres). On a grid the sum runs per row of the outer product A x B,
    sum_a (sum_b w_ab varpi_ab): short chains of additions that the CPU overlaps, instead
    of one chain through all M + 1 terms. That rounds differently from one sequential sum,
    by a few units in the last place. The leak's term is a second pass, only where
    c_w != 0.
    """
    n = z.shape[0]
    th = 0.0
    if nlev > 0:
        off_a, size_a, off_b, size_b = _grid_halves(z, p, o_scale, o_levels, nlev,
                                                    inv_sigma2, s, o_g)
        for a in range(size_a):
            ga = s[off_a + a]
            base = a * size_b
            part = 0.0
            for b in range(size_b):
                f = ga * s[off_b + b]
                part += w[base + b] * f
                dw[base + b] = c_f * f
            th += part
        size = size_a * size_b
    else:
        for i in range(n_centers):
            f = _centre_gauss(z, p, o_scale, o_centers + i * n, inv_sigma2)
            th += w[i] * f
            dw[i] = c_f * f
        size = n_centers
    dw[size] = c_f
    if c_w != 0.0:  # the leak (sigma-modification)
        for i in range(size + 1):
            dw[i] += c_w * w[i]
    return th + w[size]


def grid_scratch_size(n: int, n_levels: int) -> int:
    """Work space of :func:`rbf_features_nb` for a grid of ``n_levels`` levels on n inputs."""
    if n_levels == 0:
        return 0
    h = n // 2
    return n * n_levels + n_levels**h + n_levels ** (n - h)
