"""
A plugin for the command line
=============================

A plugin for the command line: the cart-pole of ``bring_your_own_system.py``, registered as
the plant ``my-cart-pole`` with a scenario and a design, so that every command can name it: ::

    underact --load examples/my_system_plugin.py montecarlo near-upright --plant my-cart-pole
"""

import sympy as sp

from underact.registry import Scenario
from underact.symbolic import system_from_lagrangian

x, th, xd, thd = sp.symbols("x theta x_dot theta_dot")
M_c, m, l, J, g = sp.symbols("M_c m l J g", positive=True)
T = (M_c + m) * xd**2 / 2 + m * l * sp.cos(th) * xd * thd + (J + m * l**2) * thd**2 / 2
V = m * g * l * sp.cos(th)

system = system_from_lagrangian(
    T, V, [x, th], [xd, thd], actuated=x, name="my-cart-pole",
    params={M_c: 1.0731, m: 0.230, l: 0.3302, J: 7.88e-3, g: 9.81},
    uncertain=(M_c, m, l, J), state_units=("m", "m/s", "rad", "rad/s"), input_unit="N",
    lqr_x_max=(0.3, 1.0, 0.05, 2.0), u_rated=17.2)
system.register(
    "my-cart-pole", description="a cart-pole entered as its Lagrangian",
    scenarios=[Scenario("near-upright", "nominal plant, theta(0) = 0.2 rad",
                        (0.0, 0.0, 0.2, 0.0))],
    tuned_poles=[-1.3 * 2.75**k for k in (3, 2, 1, 0)], tuned_gamma=1e-3,
    tuned_a_estimator=50.0,  # m_uu/m_au = a / cos(theta): the built-in map, so a adapts
    rbf_input_scale=(1.0, 5.0, 1.0, 10.0))
