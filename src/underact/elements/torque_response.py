"""A torque that follows its command in discrete steps: the DFKI benchmark's torque step
response.

At every sample instant (every ``period`` seconds; the integration step must divide it)
the applied torque moves a fraction ``k`` of the way to the command it receives,

    tau_k = tau_{k-1} + k (tau_des - tau_{k-1}),    tau_{-1} = 0,

and is held until the next sample (the formula of the DFKI double-pendulum benchmark's
robustness test, ``double_pendulum`` ``robustness_v2``: k_resp from 0.1 to 2). ``k`` = 1 is
a plain sample-and-hold; ``k`` < 1 a sluggish actuator (a first-order lag of
-period / ln(1 - k) seconds); 1 < ``k`` < 2 an actuator that overshoots each step, and
``k`` = 2 one whose error flips sign every sample and never shrinks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..parts import Hooks, check_real, hook, sample_steps
from ..registry import register_kind

__all__ = ["TorqueResponse"]


@hook
def _sample(k, t, u, x, c, d, p):
    if k % int(p[0]) == 0:  # p[0]: steps per sample period, p[1]: the response k
        d[0] = d[0] + p[1] * (u - d[0])


@hook
def _apply(t, u, x, c, d, p, dc):
    return d[0], 0.0


@register_kind
@dataclass(frozen=True)
class TorqueResponse:
    """tau_k = tau_{k-1} + k (tau_des - tau_{k-1}) at every sample, held between samples."""

    period: float
    k: float
    hooks = Hooks("element", {"sample": _sample, "apply": _apply})
    kind = "torque-response"
    n_continuous = 0
    n_discrete = 1

    def __post_init__(self) -> None:
        check_real("torque-response ", "period", self.period, lo=0.0, lo_open=True)
        check_real("torque-response ", "k", self.k, lo=0.0, lo_open=True, hi=2.0)

    def packed(self, *, dt: float) -> np.ndarray:
        """[steps per sample period, k] at the integration step ``dt`` (s)."""
        return np.array([float(sample_steps(self.period, dt, "torque-response period")),
                         float(self.k)])

    def initial_discrete(self) -> np.ndarray:
        """[the applied torque]: 0 before the first sample."""
        return np.zeros(1)

    def to_dict(self) -> dict:
        """``kind``, ``period`` (s) and ``k``: what :meth:`from_dict` reads."""
        return {"kind": self.kind, "period": self.period, "k": self.k}

    @classmethod
    def from_dict(cls, d: dict, nominal=None) -> TorqueResponse:
        """The element of :meth:`to_dict` (``nominal`` is not used)."""
        return cls(period=float(d["period"]), k=float(d["k"]))
