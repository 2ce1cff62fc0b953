"""Zero-order hold at a control rate: the plant's input is the controller's output sampled
every ``period`` seconds and held in between (a digital controller's DAC).

Its discrete state is the held value; it is updated at the step boundaries that are sample
instants (t = k dt with k a multiple of period/dt), so the integration step must divide the
sample period. The controller's own state still evolves continuously. ``delay = 1`` models a
one-sample computation delay: the value computed at a sample instant reaches the plant at
the next one (0 is applied over the first period).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..parts import Hooks, check_real, hook, sample_steps
from ..registry import register_kind

__all__ = ["ZeroOrderHold"]



@hook
def _sample(k, t, u, x, c, d, p):
    if k % int(p[0]) == 0:  # p[0]: steps per sample period, p[1]: delay (0 or 1 sample)
        if p[1] != 0.0:
            d[0] = d[1]
            d[1] = u
        else:
            d[0] = u


@hook
def _apply(t, u, x, c, d, p, dc):
    return d[0], 0.0


@register_kind
@dataclass(frozen=True)
class ZeroOrderHold:
    """Sample-and-hold of the plant's input at rate 1/period (period in s)."""

    period: float
    delay: int = 0
    hooks = Hooks("element", {"sample": _sample, "apply": _apply})
    kind = "zero-order-hold"
    n_continuous = 0
    n_discrete = 2

    def __post_init__(self) -> None:
        object.__setattr__(self, "period", check_real("zero-order-hold ", "period", self.period,
                                                      lo=0.0, lo_open=True))
        if self.delay not in (0, 1) or isinstance(self.delay, bool):
            raise ConfigError(f"zero-order-hold delay: must be 0 or 1 sample, got "
                              f"{self.delay!r}")

    def steps_per_sample(self, dt: float) -> int:
        """The period in integration steps of ``dt`` (s); a ConfigError unless the period is
        a whole number (>= 1) of steps."""
        return sample_steps(self.period, dt)

    def packed(self, *, dt: float) -> np.ndarray:
        """[steps per sample period, delay] at the integration step ``dt`` (s)."""
        return np.array([float(self.steps_per_sample(dt)), float(self.delay)])

    def initial_discrete(self) -> np.ndarray:
        """[the held value, the value waiting one sample]: zeros; the first sample, at
        t = 0, replaces the held one (without delay)."""
        return np.zeros(2)

    def to_dict(self) -> dict:
        """``kind``, ``period`` (s) and ``delay`` (samples): what :meth:`from_dict` reads."""
        return {"kind": self.kind, "period": self.period, "delay": self.delay}

    @classmethod
    def from_dict(cls, d: dict, nominal=None) -> ZeroOrderHold:
        """The hold of :meth:`to_dict` (``nominal`` is not used)."""
        return cls(period=d["period"], delay=int(d.get("delay", 0)))
