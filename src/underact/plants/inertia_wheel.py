"""Inertia-wheel pendulum (reaction-wheel pendulum): a motor on the pendulum spins a wheel,
and the reaction torque balances the pendulum.

State ``x = [q_w, q_w_dot, q_p, q_p_dot]``:

=====  ===========  ======  ==========================================================
index  name         unit    meaning
=====  ===========  ======  ==========================================================
0      q_w          rad     wheel angle relative to the pendulum (the actuated
                            coordinate; what the motor's encoder reads)
1      q_w_dot      rad/s   wheel speed relative to the pendulum
2      q_p          rad     pendulum angle, 0 = upright
3      q_p_dot      rad/s   pendulum angular velocity
=====  ===========  ======  ==========================================================

Input ``u``: the motor's torque on the wheel (N m); its reaction acts on the pendulum.
Disturbance ``F_d``: a torque on the pendulum (N m). Manipulator form
``M q'' + h(q, q') = B u + E F_d`` with ``q = [q_w, q_p]``, ``B = [1, 0]``, ``E = [0, 1]``:

    M = [[J_w, J_w],
         [J_w, J  ]]                         (constant)

    J_w q_w'' + J_w q_p''                = u   - b_w q_w'
    J_w q_w'' + J q_p'' - m g l sin(q_p) = F_d - b_p q_p'

``J`` is the inertia of the whole pendulum about its pivot, the wheel included (its mass
and its own inertia J_w about its axis); ``m`` and ``l`` are the total mass and the pivot
to the total centre of mass, so ``m l`` is the first mass moment. The kinetic energy is
``J q_p'^2/2 + J_w q_p' q_w' + J_w q_w'^2/2`` (the wheel's absolute speed is
``q_p' + q_w'``) and ``V = m g l cos(q_p)``; without damping ``E' = q_w' u + q_p' F_d``.
M is positive definite exactly when ``J > J_w``, which the parameters enforce. Viscous
damping of the wheel's bearing ``b_w`` and the pendulum's pivot ``b_p`` is optional (0
by default).

Normal form: M is constant, so the actuated coordinate is the shape variable and the
chain comes from the flat output ``q_p + (J_w/J) q_w``
(:class:`~underact.normal_forms.flat_output.FlatOutputNormalForm`); its chain is an exact
integrator chain on the nominal plant, with ``phi_n = -m g l cos(q_p)/(J (J - J_w)) < 0``.

Source of the ``spong-rwp`` parameter set: the reaction-wheel pendulum of Block, Åström and
Spong (*The Reaction Wheel Pendulum*, Morgan & Claypool, 2007; Mechatronic Systems Inc.),
with the values as they circulate in its courseware: J = 4.572e-3 kg m^2 (the combined
system), J_w = 2.495e-5 kg m^2 (the rotor about its centre), m = 0.3014 kg (pendulum and
rotor), l = 0.12 m (pivot to the combined centre of mass). Their consistency: the parts
(pendulum 0.2164 kg at 0.1173 m with 2.333e-4 kg m^2, rotor 0.0850 kg at 0.1270 m) give
m l = 0.03618 kg m (0.03617 from m and l) and J = 4.607e-3 kg m^2, 0.8 % above the
combined value given, which is the one used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..parts import Hooks, check_real, field_index, hook, pack
from ..registry import PlantEntry, Scenario, register_kind, register_params_type, register_plant
from .base import ManipulatorPlant, fields_dict, perturbed_copy

__all__ = ["STATE_NAMES", "InertiaWheelParams", "InertiaWheelPendulum", "PACKED",
           "UNCERTAIN_FIELDS", "INERTIA_WHEEL_PERTURBATION", "SCENARIOS"]

STATE_NAMES = ("q_w", "q_w_dot", "q_p", "q_p_dot")


@dataclass(frozen=True, slots=True)
class InertiaWheelParams:
    """Physical parameters of an inertia-wheel pendulum (SI units).

    Derived quantities (``mgl``, ``r``, ...) are properties, never stored.
    """

    J: float  # kg m^2, the whole pendulum about its pivot, wheel included
    J_w: float  # kg m^2, the wheel (rotor) about its own axis
    m: float  # kg, total mass of pendulum and wheel
    l: float  # m, pivot to the total centre of mass
    g: float = 9.81  # m/s^2
    b_w: float = 0.0  # N m s/rad, viscous damping of the wheel's bearing
    b_p: float = 0.0  # N m s/rad, viscous damping of the pendulum's pivot
    name: str = "custom"
    u_rated: float | None = None  # N m, rated (stall) torque of the motor; None if unknown

    def __post_init__(self) -> None:
        for f in ("J", "J_w", "m", "l", "g"):
            check_real("", f, getattr(self, f), lo=0.0, lo_open=True)
        for f in ("b_w", "b_p"):
            check_real("", f, getattr(self, f), lo=0.0)
        if not self.J > self.J_w:
            raise ValueError(f"J: must exceed J_w (the pendulum's inertia about its pivot "
                             f"includes the wheel's), got J = {self.J!r} <= J_w = {self.J_w!r}")
        if self.u_rated is not None:
            check_real("", "u_rated", self.u_rated, lo=0.0, lo_open=True)

    # ----- derived quantities -------------------------------------------------
    @property
    def mgl(self) -> float:
        """Gravity torque scale ``m g l`` of the pendulum (N m)."""
        return self.m * self.g * self.l

    @property
    def disturbance_scale(self) -> float:
        """Scale of a disturbance torque on the pendulum: ``m g l`` (N m)."""
        return self.mgl

    @property
    def r(self) -> float:
        """``J_w / J``: the flat output is ``q_p + r q_w``."""
        return self.J_w / self.J

    @property
    def k(self) -> float:
        """``m g l / J`` (1/s^2): the normal form's z3 = k sin(q_p)."""
        return self.mgl / self.J

    def perturbed(self, **factors: float) -> InertiaWheelParams:
        """A copy with fields multiplied by the given factors (e.g. ``m=1.25``)."""
        return perturbed_copy(self, factors, UNCERTAIN_FIELDS + ("g", "b_w", "b_p"))

    def as_array(self) -> np.ndarray:
        """Packed float64 vector of the compiled plant (layout :data:`PACKED`)."""
        return pack(self, PACKED._fields)

    def to_dict(self) -> dict:
        """Every field by name, as :class:`InertiaWheelParams` takes them."""
        return fields_dict(self)


# The packed layout of the compiled plant, generated from these names.
PACKED = field_index(InertiaWheelParams, ("J", "J_w", "m", "l", "g", "b_w", "b_p"))
# The physical parameters a Monte Carlo study or a scenario perturbs.
UNCERTAIN_FIELDS = ("J", "J_w", "m", "l")


# --- parameter sets -------------------------------------------------------------
def _spong_rwp(damping: bool = False) -> InertiaWheelParams:
    # Block, Astrom & Spong's reaction-wheel pendulum (module docstring): combined values.
    if damping:
        raise ValueError("damping: no damping values are known for the spong-rwp parameter "
                         "set; give b_w, b_p to InertiaWheelParams yourself")
    return InertiaWheelParams(
        J=4.572e-3,  # kg m^2, the combined system about the pivot
        J_w=2.495e-5,  # kg m^2, the rotor about its centre
        m=0.3014,  # kg, pendulum and rotor
        l=0.12,  # m, pivot to the combined centre of mass
        g=9.81,
        name="spong-rwp",
    )


# --- the physics, written once ------------------------------------------------------------------
def _accelerations_s(qw_dot, s, qp_dot, u, fd, J, J_w, m, l, g, b_w, b_p):
    """Accelerations (q_w'', q_p'') in closed form given s = sin(q_p).

    Subtracting the wheel's row from the pendulum's: (J - J_w) q_p'' = Q - P. Pure arithmetic
    on its arguments: the same source serves numpy arrays (with broadcasting) and, compiled
    by numba, scalars inside the simulation kernels.
    """
    P = u - b_w * qw_dot  # wheel row: J_w (q_w'' + q_p'') = P
    Q = fd - b_p * qp_dot + m * g * l * s  # pendulum row: J_w q_w'' + J q_p'' = Q
    qp_dd = (Q - P) / (J - J_w)
    qw_dd = P / J_w - qp_dd
    return qw_dd, qp_dd


inertia_wheel_accelerations_s = hook(_accelerations_s)
_P = PACKED


@hook
def _rhs(t, x, u, fd, p, dx):
    """Compiled plant hook: x' = [q_w', q_w'', q_p', q_p'']."""
    qw_dd, qp_dd = inertia_wheel_accelerations_s(
        x[1], math.sin(x[2]), x[3], u, fd, p[_P.J], p[_P.J_w], p[_P.m], p[_P.l], p[_P.g],
        p[_P.b_w], p[_P.b_p])
    dx[0] = x[1]
    dx[1] = qw_dd
    dx[2] = x[3]
    dx[3] = qp_dd


@register_kind
class InertiaWheelPendulum(ManipulatorPlant):
    """The inertia-wheel pendulum in manipulator form, with one ``dynamics`` function.

    Every method takes states with extra leading batch axes, ``x.shape == (..., 4)``.
    """

    hooks = Hooks("plant", {"rhs": _rhs})
    kind = "inertia-wheel"
    params_class = InertiaWheelParams
    uncertain_fields = UNCERTAIN_FIELDS
    state_names = STATE_NAMES
    state_units = ("rad", "rad/s", "rad", "rad/s")
    angle_name = "q_p"
    input_unit = "N·m"
    disturbance_name = "F_d"  # torque on the pendulum (N m)
    # Bryson's-rule maxima (Bryson & Ho 1975) of the LQR baseline: rad, rad/s, rad, rad/s;
    # the wheel may turn a few revolutions and spin at tens of rad/s while it balances
    lqr_x_max = (10.0, 50.0, 0.05, 1.0)

    @property
    def lqr_u_max(self) -> float:
        """Bryson's maximum input of the LQR baseline, since the parameters name no rated
        torque: m g l sin(0.2), the torque that holds the pendulum at the near-upright start
        (N m). With m g l itself (the horizontal) the wheel's loop gets a pole at -296 1/s and
        the scenarios' plant is unstable in closed loop."""
        return self.params.mgl * math.sin(0.2)

    def normal_form(self):
        """The flat-output normal form (constant M) built from these (nominal) parameters."""
        from ..normal_forms.flat_output import FlatOutputNormalForm

        p = self.params
        return FlatOutputNormalForm(r=p.r, k=p.k, actuated=0, unactuated=2,
                                    angle_name=self.angle_name)

    def to_mjcf(self, eps: float = 1e-10) -> str:
        """MJCF of the inertia-wheel pendulum: a hinge q_p about the horizontal pivot axis
        carrying the pendulum (mass m at l above the pivot, inertia about its centre of mass
        J - m l^2 - J_w on the pivot axis), and on it a hinge q_w about a parallel axis
        through the centre of mass carrying the wheel (inertia J_w about its axis, mass eps
        m, so that the pendulum body holds the mass). The timestep is the placeholder
        ``__DT__``. Requires J > m l^2 + J_w (a physical body)."""
        p = self.params
        j_c = p.J - p.m * p.l**2 - p.J_w
        if not j_c > 0:
            raise ValueError(f"J: MuJoCo needs a physical body, J > m l^2 + J_w; got J = "
                             f"{p.J!r}, m l^2 + J_w = {p.m * p.l**2 + p.J_w!r}")
        mw = eps * p.m
        return f"""<mujoco model="inertia-wheel">
  <compiler angle="radian"/>
  <option timestep="__DT__" integrator="RK4" gravity="0 0 {-p.g!r}"/>
  <worldbody>
    <body name="pendulum">
      <joint name="q_p" type="hinge" axis="0 -1 0" damping="{p.b_p!r}"/>
      <inertial pos="0 0 {p.l!r}" mass="{p.m!r}" diaginertia="{j_c!r} {j_c!r} {eps * j_c!r}"/>
      <body name="wheel" pos="0 0 {p.l!r}">
        <joint name="q_w" type="hinge" axis="0 -1 0" damping="{p.b_w!r}"/>
        <inertial pos="0 0 0" mass="{mw!r}" diaginertia="{p.J_w!r} {p.J_w!r} {p.J_w!r}"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="torque" joint="q_w" gear="1" ctrllimited="false"/>
  </actuator>
</mujoco>
"""

    def mass_matrix(self, x) -> np.ndarray:
        """M (constant), shape (..., 2, 2)."""
        p = self.params
        x = self._check_x(x)
        M = np.empty(x.shape[:-1] + (2, 2))
        M[..., 0, 0] = M[..., 0, 1] = M[..., 1, 0] = p.J_w
        M[..., 1, 1] = p.J
        return M

    def bias(self, x) -> np.ndarray:
        """h(q, q') (gravity, damping), shape (..., 2): M constant, so no Coriolis terms."""
        p = self.params
        x = self._check_x(x)
        h = np.empty(x.shape[:-1] + (2,))
        h[..., 0] = p.b_w * x[..., 1]
        h[..., 1] = -p.mgl * np.sin(x[..., 2]) + p.b_p * x[..., 3]
        return h

    def potential(self, x) -> np.ndarray:
        """V = m g l cos(q_p) (J)."""
        return self.params.mgl * np.cos(self._check_x(x)[..., 2])

    def accelerations(self, x, u, fd):
        """(q_w'', q_p''): the arithmetic the compiled hook is built from."""
        return _accelerations_s(x[..., 1], np.sin(x[..., 2]), x[..., 3], u, fd,
                                *self.params.as_array())


# --- registry entries: parameter set, scenarios, design data -------------------------------------
# The "uncertain plant" of both scenarios, in the spirit of the other plants' factors: a
# heavier pendulum with its centre of mass lower, more inertia, a lighter wheel.
INERTIA_WHEEL_PERTURBATION = {"J": 1.2, "J_w": 0.8, "m": 1.25, "l": 0.8}
_PERTURB = tuple(INERTIA_WHEEL_PERTURBATION.items())
SCENARIOS = {
    s.name: s
    for s in (
        Scenario("near-upright", "uncertain plant, q_p(0) = 0.2 rad", (0.0, 0.0, 0.2, 0.0),
                 t_final=20.0, perturbation=_PERTURB),
        Scenario("large-angle", "uncertain plant, q_p(0) = pi/3 (60 degrees)",
                 (0.0, 0.0, math.pi / 3, 0.0), t_final=20.0, perturbation=_PERTURB),
    )
}

register_params_type(InertiaWheelParams, InertiaWheelPendulum)
register_plant(PlantEntry(
    name="inertia-wheel",
    description="Block, Astrom & Spong's reaction-wheel (inertia-wheel) pendulum",
    plant_class=InertiaWheelPendulum, make=_spong_rwp, scenarios=SCENARIOS,
    reproduce_scenarios=("near-upright", "large-angle"),
    # linear-analog poles (1/s) of the repaired design: -2 * 1.5^k, k = 3, 2, 1, 0, with
    # Gamma = 3e-3 and a fixed (the estimator of a needs the shape-variable class). A sweep of
    # p0 in (1, 2, 3), r in (1.5, 2, 3), Gamma in (1e-5, 1e-4, 1e-3) on 20 plants within
    # +-20 % (seed 0) and the scenarios' plant: only p0 = 2, r = 1.5 with Gamma = 1e-3 settled
    # all 21 from both starts; faster sets (r = 3) left 9 of 21 in a limit cycle of the wheel.
    # Checked on 100 other plants (seed 1): 100/100 from both starts at Gamma 1e-3 and 3e-3
    # (median 6.8 s and 10.1 s at 3e-3), 94-95/100 at p0 = 2.5 or r = 1.75.
    tuned_poles=tuple(-2.0 * 1.5**k for k in (3, 2, 1, 0)),
    tuned_gamma=3e-3, options=(),
    designed_for={"spread": 0.2, "distribution": "each of J, J_w, m, l times an independent "
                  "factor uniform in [0.8, 1.2]", "scenarios": ("near-upright", "large-angle"),
                  "how": "a sweep of pole sets and Gamma on 20 draws, checked on 100 others"},
    # z1 in rad, z2 in rad/s, z3 in rad/s^2, z4 in rad/s^3: set before the sweep above from
    # the near-upright start, z(0) = (0.2, 0, 15.4, 0) with k = m g l/J = 77.6 1/s^2, and a
    # pendulum rate of about 2.5 rad/s (z4 = 200); the large-angle start reaches z1 = 16 rad,
    # z2 = 20 rad/s, z3 = 68 and z4 = -200, beyond the grid's outer centres in z1 and z2
    rbf_input_scale=(0.3, 2.0, 20.0, 200.0),
    source="Block, Astrom & Spong, The Reaction Wheel Pendulum (2007)"))
