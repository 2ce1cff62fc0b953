"""The bench's yardstick (plain numba) computes the benchmark's closed loop: checked against
the independent numpy reference, and it stops a run where the engine does."""

import numpy as np

from underact.bench import _setup
from underact.simulation.reference import closed_loop_reference
from underact.simulation.simulate import simulate
from underact.yardstick import yardstick_batch


def test_yardstick_follows_the_numpy_reference():
    """Three of the bench's sampled plants from paper-1, 0.05 s: final plant states and
    weights equal to the reference's to round-off (the fractional powers of the law amplify
    round-off later on, in any two implementations alike)."""
    _, ctrl, plants, x0 = _setup(3, 0)
    T, dt = 0.05, 1e-4
    X, steps = yardstick_batch(plants, ctrl, x0, t_final=T, dt=dt)
    assert np.all(steps == 500)
    for i, p in enumerate(plants):
        _, R, _ = closed_loop_reference(p, ctrl, x0[i], t_final=T, dt=dt)
        np.testing.assert_allclose(X[i, :4], R[-1, :4], rtol=1e-9, atol=1e-12)
        w_ref = R[-1, 4:]
        assert np.max(np.abs(X[i, 4:] - w_ref)) <= 1e-9 * np.max(np.abs(w_ref))
        assert np.max(np.abs(w_ref)) > 0  # the weights did adapt


def test_yardstick_stops_where_the_engine_diverges():
    """A pendulum thrown out of |phi| < pi/2 stops at the engine's step; one that stays
    runs to the end."""
    _, ctrl, plants, x0 = _setup(8, 0)
    plants = [plants[7], plants[0]]
    # run 0 crosses pi/2 with a finite state after 4.4 ms (a run that crosses usually turns
    # non-finite at once: z_2 has 1/cos(phi)); run 1 is the bench's paper-1 start
    x0 = np.array([[0.0, 0.0, 1.56, 0.2], x0[0]])
    T, dt = 0.05, 1e-4
    _, steps = yardstick_batch(plants, ctrl, x0, t_final=T, dt=dt)
    eng = simulate(plants, ctrl, x0, t_final=T, dt=dt, lanes=1)
    assert bool(eng["diverged"][0]) and not bool(eng["diverged"][1])
    assert steps[1] == 500
    assert steps[0] == int(round(eng["t_reached"][0] / dt)) < 500


def test_yardstick_refuses_what_it_does_not_compute():
    """Another plant's parameters, a wrong start shape, a design that adapts a: one error
    naming the field, not a run of the wrong equations."""
    import pytest

    from underact.controllers.finite_time import FiniteTimeController
    from underact.controllers.presets import preset_design
    from underact.registry import plant_entry

    _, ctrl, plants, x0 = _setup(2, 0)
    cart = plant_entry("cart-pole").params()
    with pytest.raises(ValueError, match="yardstick plants: .*rotary pendulum"):
        yardstick_batch([cart, cart], ctrl, x0, t_final=1e-4, dt=1e-4)
    with pytest.raises(ValueError, match=r"yardstick x0: expected shape \(2, 4\)"):
        yardstick_batch(plants, ctrl, x0[:1], t_final=1e-4, dt=1e-4)
    entry = plant_entry("qube-servo-2")
    tuned = FiniteTimeController(preset_design("tuned", entry), entry.params(), warn=False)
    with pytest.raises(ValueError, match="yardstick: written for the benchmark's design"):
        yardstick_batch(plants, tuned, x0, t_final=1e-4, dt=1e-4)
