"""Gaussian pulses on the unactuated coordinate: F_d(t) = sum_i a_i exp(-(t - c_i)^2 / (2 s_i^2)).

The perturbation criterion of the robustness suite (``underact robustness``): a push on the
pendulum, the pulse of the DFKI double-pendulum benchmark's robustness test. ``s_i`` is the
standard deviation of pulse i (s), ``c_i`` its centre (s), ``a_i`` its peak (units of the
plant's unactuated force, N m for a pendulum). A pulse is skipped beyond 8 s_i from its
centre, where it is below 1.3e-14 of its peak.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..parts import Hooks, check_real, hook
from ..registry import register_kind

__all__ = ["GaussianPulses"]


@hook
def _force(t, p):
    n = int(p[0])
    f = 0.0
    for i in range(n):
        a = p[1 + 3 * i]
        c = p[2 + 3 * i]
        s = p[3 + 3 * i]
        r = (t - c) / s
        if a != 0.0 and abs(r) < 8.0:
            f += a * math.exp(-0.5 * r * r)
    return f


@register_kind
@dataclass(frozen=True, slots=True)
class GaussianPulses:
    """Pulses ``((amplitude, centre_s, width_s), ...)``: a sum of Gaussians in time, each of
    peak ``amplitude`` at ``centre_s`` with standard deviation ``width_s`` (> 0)."""

    pulses: tuple = ()
    hooks = Hooks("disturbance", {"force": _force})
    kind = "gaussian-pulses"

    def __post_init__(self) -> None:
        try:
            rows = tuple(tuple(p) for p in self.pulses)
        except TypeError:
            raise ConfigError("disturbance pulses: expected a list of (amplitude, centre_s, "
                              "width_s)") from None
        for i, row in enumerate(rows):
            if len(row) != 3:
                raise ConfigError(f"disturbance pulses[{i}]: expected (amplitude, centre_s, "
                                  f"width_s), got {len(row)} values")
            check_real(f"disturbance pulses[{i}].", "amplitude", row[0])
            check_real(f"disturbance pulses[{i}].", "centre_s", row[1])
            check_real(f"disturbance pulses[{i}].", "width_s", row[2], lo=0.0, lo_open=True)
        object.__setattr__(self, "pulses", tuple(tuple(float(v) for v in r) for r in rows))

    def packed(self) -> np.ndarray:
        """[n, a_1, c_1, s_1, ..., a_n, c_n, s_n] for the ``force`` hook."""
        return np.array([float(len(self.pulses)), *(v for r in self.pulses for v in r)])

    def __call__(self, t):
        """F_d at times t (s)."""
        t = np.asarray(t, dtype=float)
        f = np.zeros_like(t)
        for a, c, s in self.pulses:
            f = f + a * np.exp(-0.5 * ((t - c) / s) ** 2)
        return f

    def to_dict(self) -> dict:
        """``kind`` and ``pulses``: what :meth:`from_dict` reads."""
        return {"kind": self.kind, "pulses": [list(r) for r in self.pulses]}

    @classmethod
    def from_dict(cls, d: dict, nominal=None) -> GaussianPulses:
        """The disturbance of :meth:`to_dict` (``nominal`` is not used)."""
        return cls(pulses=tuple(tuple(r) for r in d["pulses"]))
