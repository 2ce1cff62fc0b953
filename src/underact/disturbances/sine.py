"""F_d(t) = amplitude sin(omega t) on the unactuated coordinate (the paper's scenario 2)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..parts import Hooks, check_real, hook
from ..registry import register_kind

__all__ = ["SineDisturbance"]


@hook
def _force(t, p):
    if p[0] == 0.0:
        return 0.0
    return p[0] * math.sin(p[1] * t)


@register_kind
@dataclass(frozen=True, slots=True)
class SineDisturbance:
    """F_d(t) = amplitude * sin(omega * t) (units of the plant's unactuated force)."""

    amplitude: float = 0.0
    omega: float = 2.0  # rad/s
    hooks = Hooks("disturbance", {"force": _force})
    kind = "sine"

    def __post_init__(self) -> None:
        check_real("disturbance ", "amplitude", self.amplitude)
        check_real("disturbance ", "omega", self.omega)

    def packed(self) -> np.ndarray:
        """[amplitude, omega (rad/s)] for the ``force`` hook."""
        return np.array([float(self.amplitude), float(self.omega)])

    def __call__(self, t):
        """F_d at times t (s)."""
        return self.amplitude * np.sin(self.omega * np.asarray(t, dtype=float))

    def to_dict(self) -> dict:
        """``kind``, ``amplitude`` and ``omega``: what :meth:`from_dict` reads."""
        return {"kind": self.kind, "amplitude": float(self.amplitude), "omega": float(self.omega)}

    @classmethod
    def from_dict(cls, d: dict, nominal=None) -> SineDisturbance:
        """The disturbance of :meth:`to_dict` (``nominal`` is not used)."""
        return cls(amplitude=d["amplitude"], omega=d["omega"])
