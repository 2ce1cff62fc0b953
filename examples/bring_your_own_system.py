"""
Bring your own system
=====================

Bring your own system: a cart-pole written as its Lagrangian, compiled, designed for and
run like the built-in plants (the example of the usage page, docs/usage.md, run by the tests as written). ::

    python examples/bring_your_own_system.py
"""

import numpy as np
import sympy as sp

import underact as ua
from underact.symbolic import system_from_lagrangian

# coordinates, velocities and parameters as SymPy symbols
x, th, xd, thd = sp.symbols("x theta x_dot theta_dot")
M_c, m, l, J, g = sp.symbols("M_c m l J g", positive=True)
# kinetic and potential energy: a cart (x) carrying a pole (theta, 0 = upright)
T = (M_c + m) * xd**2 / 2 + m * l * sp.cos(th) * xd * thd + (J + m * l**2) * thd**2 / 2
V = m * g * l * sp.cos(th)

system = system_from_lagrangian(
    T, V, [x, th], [xd, thd], actuated=x, name="my-cart-pole",
    params={M_c: 1.0731, m: 0.230, l: 0.3302, J: 7.88e-3, g: 9.81},
    uncertain=(M_c, m, l, J), state_units=("m", "m/s", "rad", "rad/s"), input_unit="N",
    lqr_x_max=(0.3, 1.0, 0.05, 2.0), u_rated=17.2)
print(f"{system.name}: {system.case} normal form, z1 "
      f"{'in closed form' if system.closed_integral else 'tabulated'}")

nominal = system.params()
design = ua.FiniteTimeDesign(  # the built-in cart-pole's gains, adapting a (50 1/s)
    name="tuned", beta=tuple(ua.gains_from_poles([-1.3 * 2.75**k for k in range(4)])),
    gamma=1e-3, rbf=ua.RBFNetwork.grid(4, input_scale=(1.0, 5.0, 1.0, 10.0)),
    a_estimator=50.0)
controllers = {"finite-time": ua.FiniteTimeController(design, nominal),
               "lqr": ua.LQRController(nominal)}
plants = ua.random_plants(nominal, 50, spread=0.2, seed=1)  # +-20 % on M_c, m, l, J
for name, ctrl in controllers.items():
    table = ua.simulate(plants, ctrl, np.array([0.0, 0.0, 0.2, 0.0]), t_final=10.0).to_pandas()
    print(f"{name:12s} settled {int(table.settled.sum())}/50, median settling time "
          f"{table.settling_time_s.median():.2f} s, peak |u| {table.peak_abs_u.max():.1f} N")
