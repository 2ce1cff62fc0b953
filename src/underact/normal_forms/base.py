"""What the normal forms share: their domain |q_u| < limit around upright, its checks and
the messages that name it."""

from __future__ import annotations

import math

import numpy as np

from ..errors import NormalFormError

__all__ = ["AngleDomain"]


class AngleDomain:
    """The domain of a normal form: |q_u| < ``domain_limit`` (a subclass gives it, with
    ``unactuated``, the index of q_u in the state, and ``angle_name``)."""

    domain_limit: float
    unactuated: int
    angle_name: str

    def _limit_text(self) -> str:
        return "pi/2" if self.domain_limit == math.pi / 2 else f"{self.domain_limit:.6g}"

    def domain_description(self) -> str:
        """The divergence reason of a run that left the domain."""
        why = ("pendulum past horizontal; normal form undefined"
               if self.domain_limit == math.pi / 2 else "the edge of the normal form's domain")
        return f"|{self.angle_name}| reached {self._limit_text()} ({why})"

    def in_domain(self, x) -> np.ndarray:
        """|q_u| < limit at states x (..., 4): a boolean array (...); never raises."""
        x = np.asarray(x, dtype=np.float64)
        return np.abs(x[..., self.unactuated]) < self.domain_limit

    def check_domain(self, x, what: str = "x") -> np.ndarray:
        """x as an array, or a NormalFormError naming ``what`` if it is outside the domain."""
        x = np.asarray(x, dtype=np.float64)
        if x.shape[-1:] != (4,):
            raise ValueError(f"{what}: expected shape (..., 4), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise NormalFormError(f"{what}: contains nan or inf")
        qu = x[..., self.unactuated]
        if np.any(np.abs(qu) >= self.domain_limit):
            worst = float(np.max(np.abs(qu)))
            raise NormalFormError(
                f"{what}: the pendulum angle |{self.angle_name}| = {worst:.6g} rad is outside the "
                f"region |{self.angle_name}| < {self._limit_text()} = {self.domain_limit:.6g} "
                f"rad where the normal form (eq. 7) exists")
        return x
