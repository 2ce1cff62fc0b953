"""What loop elements without discrete state share: a ``sample`` hook that does nothing and
an empty discrete state."""

from __future__ import annotations

import numpy as np

from ..parts import hook

__all__ = ["no_sample", "NoDiscreteState"]


@hook
def no_sample(k, t, u, x, c, d, p):
    """The ``sample`` hook of an element that keeps no discrete state."""


class NoDiscreteState:
    """Mixin of an element with no discrete state (and, unless it says otherwise, no
    continuous state)."""

    n_continuous = 0
    n_discrete = 0

    def initial_discrete(self) -> np.ndarray:
        """No discrete state: an empty array."""
        return np.zeros(0)
