"""
A plant of your own
===================

A plant defined outside the package: a cart-pole whose cart is tied to the wall by a spring. ::

    (M_c + m) x'' + m l cos(th) th'' - m l sin(th) th'^2 + k x = u
    m l cos(th) x'' + (J + m l^2) th'' - m g l sin(th)        = F_d

Its inertia depends on the pole angle only, with m_uu/m_au = a / cos(th), a = (J + m l^2)/(m l),
so the library's normal form for that class serves it unchanged; the spring adds an
unmatched term -k x/(...) to z2' that the controllers must absorb. The physics is written
once: a pure function used by numpy and compiled by numba for the kernel's ``rhs`` hook. ::

    python examples/custom_plant.py
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

import underact as ua
from underact.normal_forms import ShapeVariableNormalForm
from underact.parts import Hooks, field_index, hook, pack
from underact.registry import register_params_type


@dataclass(frozen=True, slots=True)
class SpringCartPoleParams:
    M_c: float = 1.0731  # kg, cart (as the cart-pole preset)
    m: float = 0.230  # kg, pole
    l: float = 0.3302  # m, pivot to the pole's centre of mass
    J: float = 7.88e-3  # kg m^2, pole about its centre of mass
    k: float = 20.0  # N/m, the spring
    g: float = 9.81  # m/s^2
    name: str = "spring-cart-pole"
    u_rated: float | None = 17.2  # N

    def __post_init__(self) -> None:
        for f in ("M_c", "m", "l", "J", "k", "g"):
            v = getattr(self, f)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{f}: must be finite and > 0, got {v!r}")

    @property
    def a(self) -> float:
        return (self.J + self.m * self.l**2) / (self.m * self.l)

    @property
    def disturbance_scale(self) -> float:
        return self.m * self.g * self.l

    def perturbed(self, **factors: float) -> SpringCartPoleParams:
        return replace(self, **{k: getattr(self, k) * v for k, v in factors.items()},
                       name=f"{self.name} (perturbed)")

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


PACKED = field_index(SpringCartPoleParams, ("M_c", "m", "l", "J", "k", "g"))


def accelerations(x, x_dot, s, c, th_dot, u, fd, M_c, m, l, J, k, g):
    """(x'', th'') given s = sin(th), c = cos(th): numpy and numba from this one source."""
    Jp = J + m * l * l
    M11 = M_c + m
    M12 = m * l * c
    P = u + m * l * s * th_dot * th_dot - k * x
    Q = fd + m * g * l * s
    det = M11 * Jp - M12 * M12
    return (Jp * P - M12 * Q) / det, (M11 * Q - M12 * P) / det


_acc = hook(accelerations)
_P = PACKED


@hook
def spring_cart_pole_rhs(t, x, u, fd, p, dx):
    th = x[2]
    x_dd, th_dd = _acc(x[0], x[1], math.sin(th), math.cos(th), x[3], u, fd, p[_P.M_c],
                       p[_P.m], p[_P.l], p[_P.J], p[_P.k], p[_P.g])
    dx[0] = x[1]
    dx[1] = x_dd
    dx[2] = x[3]
    dx[3] = th_dd


class SpringCartPole:
    """The plant part: compiled hook, state table, numpy dynamics, its normal form."""

    hooks = Hooks("plant", {"rhs": spring_cart_pole_rhs})
    kind = "spring-cart-pole"
    state_names = ("x", "x_dot", "theta", "theta_dot")
    state_units = ("m", "m/s", "rad", "rad/s")
    position_indices = (0, 2)
    input_unit = "N"
    uncertain_fields = ("M_c", "m", "l", "J", "k")
    lqr_x_max = (0.3, 1.0, 0.05, 2.0)
    n_states = 4

    def __init__(self, params: SpringCartPoleParams):
        self.params = params

    def packed(self) -> np.ndarray:
        return pack(self.params, PACKED._fields)

    def dynamics(self, t, x, u, fd=0.0) -> np.ndarray:
        x = np.asarray(x, float)
        p = self.params
        x_dd, th_dd = accelerations(x[..., 0], x[..., 1], np.sin(x[..., 2]), np.cos(x[..., 2]),
                                    x[..., 3], np.asarray(u, float), np.asarray(fd, float),
                                    *(getattr(p, n) for n in PACKED._fields))
        return np.stack(np.broadcast_arrays(x[..., 1], x_dd, x[..., 3], th_dd), axis=-1)

    def linearize(self):
        eps = 1e-6
        A = np.column_stack([(self.dynamics(0, e, 0.0) - self.dynamics(0, -e, 0.0)) / (2 * eps)
                             for e in np.eye(4) * eps])
        B = ((self.dynamics(0, np.zeros(4), eps) - self.dynamics(0, np.zeros(4), -eps))
             / (2 * eps))[:, None]
        return A, B

    def normal_form(self) -> ShapeVariableNormalForm:
        return ShapeVariableNormalForm(a=self.params.a, actuated=0, unactuated=2,
                                       angle_name="theta")

    def to_dict(self) -> dict:
        return {"kind": self.kind, **self.params.to_dict()}


register_params_type(SpringCartPoleParams, SpringCartPole)


def main() -> None:
    nominal = SpringCartPoleParams()
    true = nominal.perturbed(M_c=1.2, m=1.25, l=0.8, J=1.3, k=0.8)
    design = ua.FiniteTimeDesign(
        name="tuned", beta=tuple(ua.gains_from_poles([-1.3 * 2.75**k for k in range(4)])),
        gamma=1e-3, rbf=ua.RBFNetwork.grid(4, input_scale=(1.0, 5.0, 1.0, 10.0)))
    controllers = {"tuned finite-time": ua.FiniteTimeController(design, nominal),
                   "lqr": ua.LQRController(nominal)}
    for name, ctrl in controllers.items():
        table = ua.simulate(true, ctrl, [0.0, 0.0, 0.2, 0.0], t_final=10.0)
        r = table.row(0)
        print(f"{name:18s} settled {r['settled']}, settling time {r['settling_time_s']:.3f} s, "
              f"peak |u| {r['peak_abs_u']:.2f} N, ∫u² dt {r['control_energy']:.3g} N²s, "
              f"diverged {r['diverged']}")


if __name__ == "__main__":
    main()
