"""Cart-pole (inverted pendulum on a cart): a force on the cart balances the pole.

State ``x = [x, x_dot, theta, theta_dot]``:

=====  ===========  ======  =============================================
index  name         unit    meaning
=====  ===========  ======  =============================================
0      x            m       cart position (the actuated coordinate)
1      x_dot        m/s     cart velocity
2      theta        rad     pole angle, 0 = upright
3      theta_dot    rad/s   pole angular velocity
=====  ===========  ======  =============================================

Input ``u``: force on the cart (N). Disturbance ``F_d``: torque on the pole (N m).
Manipulator form ``M(q) q'' + h(q, q') = B u + E F_d`` with ``q = [x, theta]``,
``B = [1, 0]``, ``E = [0, 1]``, s = sin(theta), c = cos(theta):

    M(theta) = [[M_c + m,   m l c  ],
                [m l c,     J + m l^2]]

    (M_c + m) x'' + m l c theta'' - m l s theta'^2 = u - B_eq x'
    m l c x'' + (J + m l^2) theta'' - m g l s     = F_d - B_p theta'

``M_c`` is the cart's mass as the force sees it (the motor rotor reflected through the
rack and pinion included), ``m``, ``l``, ``J`` the pole's mass, pivot-to-COM distance and
inertia about its COM. Energy ``E = q'^T M q' / 2 + m g l cos(theta)``; without damping
``E' = x' u + theta' F_d``. Viscous damping ``B_eq x'`` (cart) and ``B_p theta'`` (pole) is
optional (off by default, like the rotary pendulum's).

Normal form: ``m_uu/m_au = (J + m l^2)/(m l cos theta) = a / cos(theta)`` with the constant
length ``a = (J + m l^2)/(m l)``, so the cart-pole shares the rotary pendulum's
:class:`~underact.normal_forms.shape_variable.ShapeVariableNormalForm` (q_a = x, q_u =
theta). Near upright ``z2' ~ g z3`` (chain coefficients ``(1, g, 1)``), and the input gain
``phi_n = d theta''/du = -m l cos(theta)/det M`` is negative.

Sources (the ``ip02-sip`` parameter set): Quanser IP02 linear servo with the extra cart
weight and the long (24-inch) single inverted pendulum; ``config_ip02.m`` /
``setup_ip02_sip.m`` (cart, motor, gearbox, pinion, damping) and ``config_sp.m``
(pendulum) of the Quanser IP02 courseware; each value's file is named where it is set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..elements.dc_motor import MotorParams
from ..loops import MOTOR_SPREAD, RigRange
from ..parts import Hooks, check_real, field_index, hook, pack
from ..registry import PlantEntry, Scenario, register_kind, register_params_type, register_plant
from .base import ManipulatorPlant, fields_dict, perturbed_copy

__all__ = [
    "STATE_NAMES",
    "CartPoleParams",
    "CartPole",
    "PACKED",
    "UNCERTAIN_FIELDS",
    "CART_POLE_PERTURBATION",
    "SCENARIOS",
    "cart_pole_accelerations_sc",
]

STATE_NAMES = ("x", "x_dot", "theta", "theta_dot")


@dataclass(frozen=True, slots=True)
class CartPoleParams:
    """Physical parameters of a cart-pole (SI units).

    Derived quantities (``a``, ``mgl``, ...) are properties, never stored.
    """

    M_c: float  # kg, cart mass as seen by the force (reflected motor inertia included)
    m: float  # kg, pole mass
    l: float  # m, pivot to the pole's centre of mass
    J: float  # kg m^2, pole inertia about its centre of mass
    g: float = 9.81  # m/s^2
    B_eq: float = 0.0  # N s/m, viscous damping of the cart
    B_p: float = 0.0  # N m s/rad, viscous damping of the pole
    name: str = "custom"
    u_rated: float | None = None  # N, rated (stall) force of the drive; None if unknown

    def __post_init__(self) -> None:
        for f in ("M_c", "m", "l", "J", "g"):
            check_real("", f, getattr(self, f), lo=0.0, lo_open=True)
        for f in ("B_eq", "B_p"):
            check_real("", f, getattr(self, f), lo=0.0)
        if self.u_rated is not None:
            check_real("", "u_rated", self.u_rated, lo=0.0, lo_open=True)

    # ----- derived quantities -------------------------------------------------
    @property
    def a(self) -> float:
        """``(J + m l^2)/(m l)`` (m): m_uu/m_au = a / cos(theta) (the normal form's constant)."""
        return (self.J + self.m * self.l**2) / (self.m * self.l)

    @property
    def mgl(self) -> float:
        """Gravity torque scale ``m g l`` of the pole (N m)."""
        return self.m * self.g * self.l

    @property
    def disturbance_scale(self) -> float:
        """Scale of a disturbance torque on the pole: ``m g l`` (N m)."""
        return self.mgl

    def perturbed(self, **factors: float) -> CartPoleParams:
        """A copy with fields multiplied by the given factors (e.g. ``m=1.25``)."""
        return perturbed_copy(self, factors, UNCERTAIN_FIELDS + ("g", "B_eq", "B_p"))

    def as_array(self) -> np.ndarray:
        """Packed float64 vector of the compiled plant (layout :data:`PACKED`)."""
        return pack(self, PACKED._fields)

    def to_dict(self) -> dict:
        """Every field by name, as :class:`CartPoleParams` takes them."""
        return fields_dict(self)


# The packed layout of the compiled plant, generated from these names.
PACKED = field_index(CartPoleParams, ("M_c", "m", "l", "J", "g", "B_eq", "B_p"))
# The physical parameters a Monte Carlo study or a scenario perturbs.
UNCERTAIN_FIELDS = ("M_c", "m", "l", "J")


# --- parameter sets -------------------------------------------------------------
def _ip02_sip(damping: bool = False) -> CartPoleParams:
    # Quanser IP02 + extra weight + long 24-inch single inverted pendulum.
    Mc = 0.57  # kg, IP02 cart (config_ip02.m)
    Mw = 0.37  # kg, the extra cart weight (same)
    Jm = 3.9e-7  # kg m^2, motor rotor inertia (same)
    Kg = 3.71  # planetary gearbox ratio (same)
    eta_g = 1.0  # gearbox efficiency as set in setup_ip02_sip.m
    r_mp = 6.35e-3  # m, motor pinion radius (config_ip02.m)
    kt = 7.67e-3  # N m/A, motor torque constant (same)
    Rm = 2.6  # ohm, motor armature resistance (same)
    Mp = 0.230  # kg, long pendulum mass (config_sp.m)
    Lp = 0.6413  # m, long pendulum full length (same)
    return CartPoleParams(
        # cart + weight + rotor reflected, eta_g Kg^2 Jm / r_mp^2 = 0.1331 kg: 1.0731 kg
        M_c=Mc + Mw + eta_g * Kg**2 * Jm / r_mp**2,
        m=Mp,
        l=0.3302,  # m, pivot to centre of mass, lp (config_sp.m)
        J=Mp * Lp**2 / 12,  # = 7.88e-3 kg m^2 about the COM, Jp (config_sp.m)
        g=9.81,
        B_eq=5.4 if damping else 0.0,  # N s/m, Beq of the cart with the weight (config_ip02.m)
        B_p=0.0024 if damping else 0.0,  # N m s/rad, pendulum pivot, Bp (config_sp.m)
        name="ip02-sip",
        # Kg kt V/(Rm r_mp) at 10 V: 3.71 * 7.67e-3 * 10 / (2.6 * 6.35e-3) = 17.2 N
        u_rated=Kg * kt * 10.0 / (Rm * r_mp),
    )


# --- the physics, written once ------------------------------------------------------------------
def _accelerations_sc(x_dot, s, c, th_dot, u, fd, M_c, m, l, J, g, B_eq, B_p):
    """Accelerations (x'', theta'') in closed form given s = sin(theta), c = cos(theta).

    Cramer's rule on the 2x2 manipulator form. Pure arithmetic on its arguments: the same
    source serves numpy arrays (with broadcasting) and, compiled by numba, scalars inside
    the simulation kernels.
    """
    Mt = M_c + m
    Jp = J + m * l * l
    mlc = m * l * c
    P = u - B_eq * x_dot + m * l * s * th_dot * th_dot  # cart row, everything but M q''
    Q = fd - B_p * th_dot + m * g * l * s  # pole row
    det = Mt * Jp - mlc * mlc
    x_dd = (Jp * P - mlc * Q) / det
    th_dd = (Mt * Q - mlc * P) / det
    return x_dd, th_dd


def _accelerations(x_dot, th, th_dot, u, fd, M_c, m, l, J, g, B_eq, B_p):
    """Accelerations (x'', theta'') at pole angle theta."""
    return _accelerations_sc(x_dot, np.sin(th), np.cos(th), th_dot, u, fd, M_c, m, l, J, g,
                             B_eq, B_p)


cart_pole_accelerations_sc = hook(_accelerations_sc)
_P = PACKED


@hook
def _rhs(t, x, u, fd, p, dx):
    """Compiled plant hook: x' = [x', x'', theta', theta'']."""
    th = x[2]
    x_dd, th_dd = cart_pole_accelerations_sc(
        x[1], math.sin(th), math.cos(th), x[3], u, fd, p[_P.M_c], p[_P.m], p[_P.l], p[_P.J],
        p[_P.g], p[_P.B_eq], p[_P.B_p])
    dx[0] = x[1]
    dx[1] = x_dd
    dx[2] = x[3]
    dx[3] = th_dd


@register_kind
class CartPole(ManipulatorPlant):
    """The cart-pole plant in manipulator form, with one ``dynamics`` function.

    Every method takes states with extra leading batch axes, ``x.shape == (..., 4)``.
    """

    hooks = Hooks("plant", {"rhs": _rhs})
    kind = "cart-pole"
    params_class = CartPoleParams
    uncertain_fields = UNCERTAIN_FIELDS
    state_names = STATE_NAMES
    state_units = ("m", "m/s", "rad", "rad/s")
    angle_name = "theta"
    input_unit = "N"
    disturbance_name = "F_d"  # torque on the pole (N m)
    # Bryson's-rule maxima (Bryson & Ho 1975) of the LQR baseline: m, m/s, rad, rad/s;
    # 0.3 m is the IP02 software travel limit (+-0.3 m about the track's centre).
    lqr_x_max = (0.3, 1.0, 0.05, 2.0)

    # --- manipulator form ---------------------------------------------------------------------
    def to_mjcf(self, eps: float = 1e-10) -> str:
        """MJCF of the cart-pole: a slide joint x and a hinge theta about the horizontal axis
        (positive theta moves the pole's centre of mass towards +x); the pole's centre of
        mass at l along its length with inertias (J, J, eps J). The cart does not rotate,
        so its rotational inertia (here M_c times 1 m^2) never enters. The timestep is the
        placeholder ``__DT__``."""
        p = self.params
        return f"""<mujoco model="cart-pole">
  <compiler angle="radian"/>
  <option timestep="__DT__" integrator="RK4" gravity="0 0 {-p.g!r}"/>
  <worldbody>
    <body name="cart">
      <joint name="x" type="slide" axis="1 0 0" damping="{p.B_eq!r}"/>
      <inertial pos="0 0 0" mass="{p.M_c!r}" diaginertia="{p.M_c!r} {p.M_c!r} {p.M_c!r}"/>
      <body name="pole">
        <joint name="theta" type="hinge" axis="0 1 0" damping="{p.B_p!r}"/>
        <inertial pos="0 0 {p.l!r}" mass="{p.m!r}" diaginertia="{p.J!r} {p.J!r} {eps * p.J!r}"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="force" joint="x" gear="1" ctrllimited="false"/>
  </actuator>
</mujoco>
"""

    def mass_matrix(self, x) -> np.ndarray:
        """M(q), shape (..., 2, 2)."""
        p = self.params
        x = self._check_x(x)
        c = np.cos(x[..., 2])
        M = np.empty(x.shape[:-1] + (2, 2))
        M[..., 0, 0] = p.M_c + p.m
        M[..., 0, 1] = M[..., 1, 0] = p.m * p.l * c
        M[..., 1, 1] = p.J + p.m * p.l**2
        return M

    def bias(self, x) -> np.ndarray:
        """h(q, q') (centrifugal, gravity, damping), shape (..., 2)."""
        p = self.params
        x = self._check_x(x)
        xd, th, thd = x[..., 1], x[..., 2], x[..., 3]
        s = np.sin(th)
        h = np.empty(x.shape[:-1] + (2,))
        h[..., 0] = -p.m * p.l * s * thd**2 + p.B_eq * xd
        h[..., 1] = -p.m * p.g * p.l * s + p.B_p * thd
        return h

    def potential(self, x) -> np.ndarray:
        """V = m g l cos(theta) (J)."""
        return self.params.mgl * np.cos(self._check_x(x)[..., 2])

    def accelerations(self, x, u, fd):
        """(x'', theta''): the arithmetic the compiled hook is built from."""
        return _accelerations(x[..., 1], x[..., 2], x[..., 3], u, fd, *self.params.as_array())


# --- registry entries: parameter set, scenarios, design data -------------------------------------
# The "uncertain plant" of both scenarios: heavier cart and pole, shorter COM distance,
# larger pole inertia (the same spirit as the rotary pendulum's paper-1 factors).
CART_POLE_PERTURBATION = {"M_c": 1.2, "m": 1.25, "l": 0.8, "J": 1.3}
_PERTURB = tuple(CART_POLE_PERTURBATION.items())
SCENARIOS = {
    s.name: s
    for s in (
        Scenario("near-upright", "uncertain plant, theta(0) = 0.2 rad", (0.0, 0.0, 0.2, 0.0),
                 perturbation=_PERTURB),
        Scenario("large-angle", "uncertain plant, theta(0) = pi/3 (60 degrees)",
                 (0.0, 0.0, math.pi / 3, 0.0), perturbation=_PERTURB),
    )
}

register_params_type(CartPoleParams, CartPole)
register_plant(PlantEntry(
    name="cart-pole", description="Quanser IP02 cart with the long single inverted pendulum",
    plant_class=CartPole, make=_ip02_sip, scenarios=SCENARIOS,
    reproduce_scenarios=("near-upright", "large-angle"),
    # linear-analog poles (1/s) of the repaired design: -1.3 * 2.75^k, k = 3, 2, 1, 0, i.e.
    # beta = (0.842, 3.26, 10.8, 41.7), chosen by a sweep of -p0 r^k (p0 = 0.8..2, r = 2.5..4):
    # this set settles both scenarios at Gamma = 3e-4, 1e-3 and 3e-3, and at Gamma = 1e-3 so
    # do its neighbours p0 = 1.2, 1.4 and r = 2.5, 3; the peak force is the first sample,
    # 25 N near upright (1.4 x the rated force) and 114 N from 60 degrees
    tuned_poles=tuple(-1.3 * 2.75**k for k in (3, 2, 1, 0)),
    # Gamma: at 1e-4 (the rotary pendulum's) the large-angle scenario settles only for
    # scattered pole sets; 1e-3 settles the whole neighbourhood above
    tuned_gamma=1e-3, options=(),
    # adapting a (docs/robustness.md) from the nominal a; the gains are the earlier ones
    tuned_a_estimator=50.0,
    designed_for={"spread": 0.2, "distribution": "each of M_c, m, l, J times an independent "
                  "factor uniform in [0.8, 1.2]", "scenarios": ("near-upright", "large-angle"),
                  "how": "the earlier gains with the estimator of a, checked on 300 draws"},
    nominal_tuned_poles=tuple(-1.3 * 2.75**k for k in (3, 2, 1, 0)), nominal_tuned_gamma=1e-3,
    # z1 in m, z2 in m/s, z3 in rad, z4 in rad/s: each scale is the range z reaches in the
    # large-angle scenario (z1(0) = 0.57 m, |z1| up to 1.4 m, |z2| 3.7 m/s, |z4| 9.2 rad/s),
    # so the grid {-1, 0, 1} x scale spans the operating region
    rbf_input_scale=(1.0, 5.0, 1.0, 10.0),
    # IP02: Rm = 2.6 ohm, kt = km = 7.67e-3, Kg = 3.71, eta_g = eta_m = 1 as set in
    # setup_ip02_sip.m, motor pinion radius 6.35e-3 m (config_ip02.m), +-10 V; the cart
    # encoder gives 4096 counts per turn of its 0.01483 m pinion, 2 pi 0.01483/4096 =
    # 2.27e-5 m per count; the pendulum's 4096 counts/rev (config_ip02.m, config_sp.m)
    motor=MotorParams(Rm=2.6, kt=7.67e-3, km=7.67e-3, v_max=10.0, Kg=3.71, r=6.35e-3,
                      name="ip02"),
    encoder_resolution=(2 * math.pi * 0.01482975 / 4096, 2 * math.pi / 4096),
    # `python examples/hardware_sweep.py --plant cart-pole`: 40/40 under the realistic loop
    hardware_poles=tuple(-1.0 * 2.5**k for k in (3, 2, 1, 0)),
    rig_spread=(
        *MOTOR_SPREAD,
        RigRange("plant", "B_eq", 4.3, 5.4, mode="value",
                 source="the cart's viscous damping, N s/m: Quanser's config_ip02.m gives 4.3 "
                        "without and 5.4 with the extra weight"),
        RigRange("plant", "B_p", 0.5, 2.0, law="log-uniform",
                 source="pendulum damping Bp = 0.0024 (config_sp.m) within a factor 2: an "
                        "estimate"),
    ),
    # the cart's travel: +-0.3 m from the centre of the IP02's track, a failure on the rig
    track_limit=0.3,
    source="Quanser IP02 config_ip02.m / setup_ip02_sip.m and config_sp.m"))
