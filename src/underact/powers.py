"""Fractional powers of possibly negative reals (docs/controller.md, notation).

For a rational exponent p = a/b with b odd the real power of a negative number
is defined:

* a odd  -> ``spow(x, p) = sign(x) |x|**p`` (odd function, keeps the sign);
* a even -> ``|x|**p`` (even function).

Every fractional power of the finite-time controller (eq. 14, 28, 51, 55) is
one of these two.  ``x**p`` on a negative float gives nan and is never used.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

from .parts import hook

__all__ = ["spow", "apow", "rational_power", "homogeneous_exponents", "spow_nb"]


def spow(x, p: float):
    """Sign-preserving power ``sign(x) * |x|**p`` (odd/odd rational exponents)."""
    return np.sign(x) * np.abs(x) ** p


def apow(x, p: float):
    """Even power ``|x|**p`` (even/odd rational exponents)."""
    return np.abs(x) ** p


def rational_power(x, p: Fraction | tuple[int, int]):
    """Real power ``x**(a/b)`` for ``b`` odd, choosing the branch by the parity of ``a``.

    Raises
    ------
    ValueError
        If the reduced denominator is even (no real power of a negative number).
    """
    frac = Fraction(*p) if isinstance(p, tuple) else Fraction(p)
    if frac.denominator % 2 == 0:
        raise ValueError(
            f"exponent {frac}: denominator must be odd for a real power of a negative number"
        )
    if frac.numerator % 2 == 0:
        return apow(x, float(frac))
    return spow(x, float(frac))


def homogeneous_exponents(n: int, tau: float | Fraction | None = None) -> np.ndarray:
    """Exponents q_1..q_{n+1} of the adding-a-power-integrator design.

    ``q_k = 1 + (k - 1) tau``; the paper's choice is tau = -2/(4n+1), which gives
    ``q_k = (4n + 3 - 2k)/(4n + 1)`` (eq. 14).  tau = 0 gives
    q_k = 1, the asymptotic (linear) backstepping controller.

    Parameters
    ----------
    n : int
        Chain length (>= 1).
    tau : float, optional
        Degree of homogeneity in (-1/n, 0]. Defaults to the paper's -2/(4n+1).
    """
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n: chain length must be an integer >= 1, got {n!r}")
    if tau is None:
        tau = Fraction(-2, 4 * n + 1)
    tau_f = float(tau)
    if not np.isfinite(tau_f) or not (-1.0 / n < tau_f <= 0.0):
        raise ValueError(f"tau: degree of homogeneity must lie in (-1/n, 0] = (-{1 / n:g}, 0], "
                         f"got {tau_f!r}")
    k = np.arange(1, n + 2)
    if isinstance(tau, Fraction):
        return np.array([float(1 + (int(kk) - 1) * tau) for kk in k])
    return 1.0 + (k - 1) * tau_f


@hook
def spow_nb(x, p):
    """Compiled scalar :func:`spow` (0 at x = 0, never x**p of a negative x).

    Branch-free: one power and two selects, so that its lane version
    (:mod:`underact.simulation.vectorize`) costs one vector power, not one per branch. The
    power is exp(p log|x|): glibc's vector log and exp together take 0.55-0.66 of the time
    of its vector pow, libm's scalar ones 0.86-0.95 of scalar pow's (AVX2,
    ``python benchmarks/power_cost.py``).
    The price is the rounding of p log|x|: a relative error of up to about |p log|x||
    units in the last place where pow rounds to within one (at most 6.4e-15 relative over
    2000 random |x| in 1e-12..1e4 and p in 0.3..2). log(0) = -inf gives 0.
    """
    r = math.exp(p * math.log(abs(x)))
    return r if x > 0.0 else (-r if x < 0.0 else 0.0)
