"""The zero-order hold and its one-sample computation delay, hook by hook."""

import numpy as np
import pytest

from underact.elements.zero_order_hold import ZeroOrderHold, _apply, _sample
from underact.errors import ConfigError


@pytest.mark.parametrize("delay", [0, 1])
def test_hold_and_delay(delay):
    z = ZeroOrderHold(period=3e-4, delay=delay)
    p = z.packed(dt=1e-4)
    d = z.initial_discrete()
    x, c, dc = np.zeros(4), np.zeros(0), np.zeros(0)
    applied = []
    for k in range(9):  # the command is k; samples at k = 0, 3, 6
        _sample(k, k * 1e-4, float(k), x, c, d, p)
        applied.append(_apply(k * 1e-4, float(k), x, c, d, p, dc)[0])
    want = [0, 0, 0, 3, 3, 3, 6, 6, 6] if delay == 0 else [0, 0, 0, 0, 0, 0, 3, 3, 3]
    assert applied == want


def test_bad_delay():
    with pytest.raises(ConfigError, match="delay"):
        ZeroOrderHold(period=1e-3, delay=2)
    assert ZeroOrderHold.from_dict(ZeroOrderHold(1e-3, 1).to_dict()) == ZeroOrderHold(1e-3, 1)
