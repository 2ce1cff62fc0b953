"""Export to python-control: the plant as an nlsys, linearized at upright."""

import numpy as np
import pytest

control = pytest.importorskip("control")

import underact as ua  # noqa: E402
from underact.registry import plant_for  # noqa: E402


@pytest.mark.parametrize("name,eig", [("qube-servo-2", 13.0), ("rotpen", 9.9)])
def test_rotary_linearization_matches_the_hand_derived_one(name, eig):
    """At upright, M0 q'' = [u, m g l phi]: A and B from the parameters by hand, and the
    open-loop eigenvalues 0, 0, +-eig rad/s the parameter tables give."""
    p = ua.plant_params(name)
    sys = plant_for(p).to_nlsys()
    lin = sys.linearize(np.zeros(4), [0.0, 0.0])
    M0 = np.array([[p.I + p.m * p.L**2, p.m * p.l * p.L], [p.m * p.l * p.L, p.J + p.m * p.l**2]])
    Mi = np.linalg.inv(M0)
    A = np.zeros((4, 4))
    A[0, 1] = A[2, 3] = 1.0
    A[[1, 3], 2] = Mi[:, 1] * p.m * p.g * p.l
    B = np.zeros((4, 2))
    B[[1, 3], 0] = Mi[:, 0]
    B[[1, 3], 1] = Mi[:, 1]
    np.testing.assert_allclose(lin.A, A, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(lin.B, B, rtol=1e-6, atol=1e-9)
    ev = np.sort(np.abs(np.linalg.eigvals(lin.A)))
    assert ev[:2] == pytest.approx([0, 0], abs=1e-6) and ev[2:] == pytest.approx([eig] * 2,
                                                                                  abs=0.05)
    assert sys.ninputs == 2 and sys.nstates == 4 and list(sys.input_labels) == ["u", "F_d"]


def test_nlsys_response_equals_our_engine():
    """control.input_output_response of the exported system against our compiled engine,
    unforced from 0.3 rad (solve_ivp inside python-control at tight tolerance)."""
    p = ua.plant_params("cart-pole")
    sys = plant_for(p).to_nlsys()
    t = np.linspace(0.0, 1.0, 101)
    x0 = np.array([0.0, 0.0, 0.3, 0.0])
    r = control.input_output_response(sys, t, np.zeros((2, t.size)), x0,
                                      solve_ivp_kwargs={"rtol": 1e-11, "atol": 1e-12})
    ours = ua.simulate([p], None, x0, t_final=1.0, dt=1e-4, save_every=100).run(0)
    np.testing.assert_allclose(r.states.T, ours.x, rtol=0, atol=1e-8)
