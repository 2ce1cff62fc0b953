"""An input set from outside the loop: the plant's input is the element's discrete state
d[0], written between two runs of the kernel and held over the next (an environment's
action over its control period). Without a controller, it is the loop's only source of
input."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..parts import Hooks
from .base import no_sample
from .zero_order_hold import _apply as _held  # the same hook: the plant's input is d[0]

__all__ = ["ExternalInput"]


@dataclass(frozen=True)
class ExternalInput:
    """The plant's input is d[0], which the caller writes between runs (no parameters)."""

    hooks = Hooks("element", {"sample": no_sample, "apply": _held})
    kind = "external-input"
    n_continuous = 0
    n_discrete = 1

    def packed(self, *, dt: float) -> np.ndarray:
        """No parameters (``dt`` is not used)."""
        return np.zeros(0)

    def initial_discrete(self) -> np.ndarray:
        """[the input]: 0 until the caller writes one."""
        return np.zeros(1)
