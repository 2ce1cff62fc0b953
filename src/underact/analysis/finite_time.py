"""Finite-time analysis: the settling-time bound of Lemma 1 and the decay signature (docs/controller.md).

Lemma 1: if V' + c V^alpha <= 0 with 0 < alpha < 1, then T <= V(z0)^(1-alpha) / (c (1-alpha)).

With the homogeneous weights of eq. (14) every e_k has weight 1 and the closed loop has
degree tau, so V = sum_k |e_k|^(1+S) / (1+S) has degree 1+S and V' degree 1+S+tau = 2S:
alpha = 2S/(1+S) (docs/controller.md). The paper's constant c comes from bounds on the
unknown uncertainties and is not computable; here c is the largest constant for which
V' + c V^alpha <= 0 holds along the simulated run up to its settling time,
c = min_t (-V'/V^alpha). Where V grows at some instant (c <= 0) the lemma gives no bound
from that start, and the report says so ("vacuous"). A bound computed this way is a
consistency check of a run against Lemma 1, not an a-priori guarantee.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..controllers.finite_time import FiniteTimeController
from ..controllers.wrapped import unwrap
from ..simulation.reference import ReferenceFiniteTime
from ..simulation.table import SimulationResult

__all__ = ["Lemma1Bound", "lemma1_bound", "decade_times", "lyapunov_along"]


@dataclass(frozen=True, slots=True)
class Lemma1Bound:
    """The settling-time bound of Lemma 1 for one run, or why there is none.

    Attributes
    ----------
    applicable : bool
        A finite-time controller with tau < 0 and a run that settled.
    vacuous : bool
        V grows somewhere before settling (c <= 0): the lemma gives no bound.
    bound_s, measured_s : float or None
        The bound ``V0^(1-alpha) / (c (1-alpha))`` and the measured settling time (s).
    alpha, c, V0 : float or None
        The exponent ``2S/(1+S)``, the constant ``min_t (-V'/V^alpha)`` of the run and V at t = 0.
    reason : str
        What was computed, or why nothing was.
    """

    applicable: bool  # finite-time controller with tau < 0 and a settled run
    vacuous: bool  # V grows somewhere before settling: no bound
    bound_s: float | None
    measured_s: float | None
    alpha: float | None
    c: float | None
    V0: float | None
    reason: str

    def to_dict(self) -> dict:
        """The fields as a plain dict."""
        return asdict(self)

    def describe(self) -> str:
        """One line: the bound with alpha, c, V0 and the measured time, or why there is none."""
        if not self.applicable or self.vacuous:
            return f"Lemma 1 bound: none ({self.reason})"
        return (f"Lemma 1 bound T <= {self.bound_s:.4g} s (alpha = {self.alpha:.4g}, "
                f"c = {self.c:.4g}, V0 = {self.V0:.4g}); measured {self.measured_s:.4g} s")


def lyapunov_along(result: SimulationResult, controller: FiniteTimeController) -> tuple:
    """(t, V) with V = sum_k |e_k|^(1+S)/(1+S) along the stored trajectory (for a design that
    adapts a, on the z the law used: eq. (7) with a_hat from the stored controller state)."""
    S = controller.design.S
    ref = ReferenceFiniteTime.of(controller)
    z = controller.normal_form.to_normal(result.x)
    if controller.adapts_a:
        z = ref.estimate(z, result.theta_hat)[0]
    e = ref.errors(z)
    V = np.sum(np.abs(e) ** (1.0 + S), axis=-1) / (1.0 + S)
    return result.t, V


def lemma1_bound(result: SimulationResult, controller) -> Lemma1Bound:
    """Evaluate Lemma 1 for a run of a finite-time controller (see module docstring)."""
    m = result.metrics
    inner = unwrap(controller)[0]
    if not isinstance(inner, FiniteTimeController):
        return Lemma1Bound(False, False, None, m.settling_time_s, None, None, None,
                           "not a finite-time controller")
    tau = inner.gains.q[1] - 1.0
    if tau >= 0.0:
        return Lemma1Bound(False, False, None, m.settling_time_s, None, None, None,
                           "tau = 0: asymptotic, alpha = 1")
    if not m.settled:
        return Lemma1Bound(False, False, None, None, None, None, None,
                           "run did not settle (diverged or bounded residual)")
    S = inner.design.S
    alpha = 2.0 * S / (1.0 + S)
    t, V = lyapunov_along(result, inner)
    keep = t <= m.settling_time_s
    t, V = t[keep], V[keep]
    if len(t) < 3 or V[0] <= 0:
        return Lemma1Bound(True, True, None, m.settling_time_s, alpha, None, None,
                           "too few samples before settling")
    dV = np.gradient(V, t)
    pos = V > 1e-300
    ratio = -dV[pos] / V[pos] ** alpha
    c = float(np.min(ratio))
    if c <= 0:
        t_up = float(t[pos][np.argmin(ratio)])
        return Lemma1Bound(True, True, None, m.settling_time_s, alpha, c, float(V[0]),
                           f"V grows at t = {t_up:.4g} s, so no c > 0 satisfies V' + c V^alpha "
                           f"<= 0 along this run")
    bound = float(V[0] ** (1.0 - alpha) / (c * (1.0 - alpha)))
    return Lemma1Bound(True, False, bound, m.settling_time_s, alpha, c, float(V[0]),
                       "c from the run itself (a consistency check, not an a-priori bound)")


def decade_times(t, signal, levels=(1e-1, 1e-2, 1e-3, 1e-4, 1e-5)) -> np.ndarray:
    """First time ``signal`` drops below each level (nan where it never does)."""
    t = np.asarray(t)
    s = np.asarray(signal)
    out = np.full(len(levels), np.nan)
    for i, lv in enumerate(levels):
        idx = np.flatnonzero(s < lv)
        if idx.size:
            out[i] = t[idx[0]]
    return out
