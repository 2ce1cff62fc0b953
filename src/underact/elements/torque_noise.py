"""Noise on the torque: the plant gets the command plus a Gaussian number drawn at every
sample instant and held until the next (the DFKI benchmark's torque-noise criterion).

    u = u_cmd + std n_j,    n_j standard normal, j the sample index (every ``period`` s)

The numbers come from the same counter-based generator as the lab sensors' noise
(:func:`underact.sensors.lab.normal_draw`: SplitMix64 of the seed and the sample index,
then Box-Muller, channel 0), so a run's noise depends on its seed alone, in any batch and on
any engine path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..parts import Hooks, check_real, hook, sample_steps
from ..registry import register_kind
from ..sensors.lab import _normal

__all__ = ["TorqueNoise"]


@hook
def _sample(k, t, u, x, c, d, p):
    m = int(p[0])  # p[0]: steps per sample period, p[1]: std, p[2]: seed
    if k % m == 0:
        d[0] = p[1] * _normal(int(p[2]), k // m, 0)


@hook
def _apply(t, u, x, c, d, p, dc):
    return u + d[0], 0.0


@register_kind
@dataclass(frozen=True)
class TorqueNoise:
    """u = u_cmd + std n_j, n_j drawn at each sample and held (input units)."""

    period: float
    std: float
    seed: int = 0
    hooks = Hooks("element", {"sample": _sample, "apply": _apply})
    kind = "torque-noise"
    n_continuous = 0
    n_discrete = 1

    def __post_init__(self) -> None:
        check_real("torque-noise ", "period", self.period, lo=0.0, lo_open=True)
        check_real("torque-noise ", "std", self.std, lo=0.0)
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                or not 0 <= self.seed < 2**53:
            raise ConfigError(f"torque-noise seed: must be an integer in [0, 2^53), got "
                              f"{self.seed!r}")

    def packed(self, *, dt: float) -> np.ndarray:
        """[steps per sample period, std, seed] at the integration step ``dt`` (s)."""
        return np.array([float(sample_steps(self.period, dt, "torque-noise period")),
                         float(self.std), float(self.seed)])

    def initial_discrete(self) -> np.ndarray:
        """[the noise held over the current sample]: 0 before the first."""
        return np.zeros(1)

    def to_dict(self) -> dict:
        """``kind``, ``period`` (s), ``std`` and ``seed``: what :meth:`from_dict` reads."""
        return {"kind": self.kind, "period": self.period, "std": self.std, "seed": self.seed}

    @classmethod
    def from_dict(cls, d: dict, nominal=None) -> TorqueNoise:
        """The element of :meth:`to_dict` (``nominal`` is not used)."""
        return cls(period=float(d["period"]), std=float(d["std"]), seed=int(d["seed"]))
