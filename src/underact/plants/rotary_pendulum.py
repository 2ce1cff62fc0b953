"""Rotary inverted (Furuta) pendulum, eq. (60)-(61) of Ghommam & Chemori (2017).

State (eq. 60), ``x = [theta, theta_dot, phi, phi_dot]``:

=====  ===========  ======  =============================================
index  name         unit    meaning
=====  ===========  ======  =============================================
0      theta        rad     arm angle
1      theta_dot    rad/s   arm angular velocity
2      phi          rad     pendulum angle, 0 = upright
3      phi_dot      rad/s   pendulum angular velocity
=====  ===========  ======  =============================================

Input ``u``: motor torque on the arm (N m). Disturbance ``F_d``: torque on the
pendulum (N m). Manipulator form ``M(q) q'' + h(q, q') = B u + E F_d`` with
``q = [theta, phi]``, ``B = [1, 0]``, ``E = [0, 1]`` and (docs/model.md)

    M(phi) = [[I + m L^2 + K s^2,  m l L c],
              [m l L c,            J + m l^2]]

``K = m l^2`` in the paper's reduced model (eq. 61, Quanser's workbook) and
``K = J + m l^2`` for a slender rigid pendulum (Cazzolato & Prime, "On the
dynamics of the Furuta pendulum", J. Control Sci. Eng. 2011; docs/model.md).
Viscous damping ``Dr theta_dot`` and ``Dp phi_dot`` is optional (0 in the paper).

References: docs/model.md (the model, both variants, the parameters and their sources).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..elements.dc_motor import MotorParams
from ..errors import ConfigError
from ..loops import MOTOR_SPREAD, RigRange
from ..parts import Hooks, field_index, hook, pack
from ..registry import PlantEntry, Scenario, register_kind, register_params_type, register_plant
from .base import ManipulatorPlant, fields_dict, perturbed_copy

__all__ = [
    "STATE_NAMES",
    "MODELS",
    "RotaryPendulumParams",
    "RotaryPendulum",
    "PLANT_PRESETS",
    "plant_params",
    "PAPER1_PERTURBATION",
    "pendulum_accelerations_sc",
    "PACKED",
]

STATE_NAMES = ("theta", "theta_dot", "phi", "phi_dot")
MODELS = ("reduced", "rigid")


@dataclass(frozen=True, slots=True)
class RotaryPendulumParams:
    """Physical parameters of a rotary pendulum (SI units).

    Derived quantities (``a``, ``mgl``, ...) are properties, never stored.
    """

    m: float  # kg, pendulum mass
    l: float  # m, pivot to the pendulum's centre of mass
    J: float  # kg m^2, pendulum inertia about its centre of mass
    L: float  # m, arm length (motor axis to pendulum pivot)
    I: float  # kg m^2, arm inertia about the motor axis
    g: float = 9.81  # m/s^2
    Dr: float = 0.0  # N m s/rad, viscous damping of the arm
    Dp: float = 0.0  # N m s/rad, viscous damping of the pendulum
    model: str = "reduced"  # "reduced" (eq. 61) or "rigid" (slender rigid body)
    name: str = "custom"
    u_rated: float | None = None  # N m, rated (stall) torque of the motor; None if unknown

    def __post_init__(self) -> None:
        for f in ("m", "l", "J", "L", "I", "g"):
            v = getattr(self, f)
            if not isinstance(v, (int, float, np.floating, np.integer)) or isinstance(v, bool):
                raise TypeError(f"{f}: expected a real number, got {type(v).__name__}")
            if not math.isfinite(v) or v <= 0.0:
                raise ValueError(f"{f}: must be finite and > 0, got {v!r}")
        for f in ("Dr", "Dp"):
            v = getattr(self, f)
            if not isinstance(v, (int, float, np.floating, np.integer)) or isinstance(v, bool):
                raise TypeError(f"{f}: expected a real number, got {type(v).__name__}")
            if not math.isfinite(v) or v < 0.0:
                raise ValueError(f"{f}: must be finite and >= 0, got {v!r}")
        if self.model not in MODELS:
            raise ValueError(f"model: must be one of {MODELS}, got {self.model!r}")
        if self.u_rated is not None and not (isinstance(self.u_rated, (int, float))
                                             and math.isfinite(self.u_rated)
                                             and self.u_rated > 0):
            raise ValueError(f"u_rated: must be finite and > 0 (N m), got {self.u_rated!r}")

    # ----- derived quantities -------------------------------------------------
    @property
    def a(self) -> float:
        """``(J + m l^2)/(m l L)``: -b2/b4 = a / cos(phi) (docs/normal_form.md)."""
        return (self.J + self.m * self.l**2) / (self.m * self.l * self.L)

    @property
    def mgl(self) -> float:
        """Gravity torque scale ``m g l`` of the pendulum (N m)."""
        return self.m * self.g * self.l

    @property
    def disturbance_scale(self) -> float:
        """Scale of a disturbance on the pendulum: ``m g l`` (N m)."""
        return self.mgl

    @property
    def K(self) -> float:
        """Coefficient of sin^2(phi) in M11: ``m l^2`` (reduced) or ``J + m l^2`` (rigid)."""
        return self.m * self.l**2 if self.model == "reduced" else self.J + self.m * self.l**2

    def perturbed(self, **factors: float) -> RotaryPendulumParams:
        """A copy with fields multiplied by the given factors (e.g. ``m=1.25``)."""
        return perturbed_copy(self, factors, UNCERTAIN_FIELDS + ("g", "Dr", "Dp"))

    def as_array(self) -> np.ndarray:
        """Packed float64 vector of the compiled plant (layout :data:`PACKED`)."""
        return pack(self, PACKED._fields)

    def to_dict(self) -> dict:
        """Every field by name, as :class:`RotaryPendulumParams` takes them."""
        return fields_dict(self)


# The packed layout of the compiled plant: derived K included, generated from these names.
PACKED = field_index(RotaryPendulumParams, ("m", "l", "J", "L", "I", "g", "Dr", "Dp", "K"))
# The physical parameters a Monte Carlo study or a scenario perturbs.
UNCERTAIN_FIELDS = ("m", "l", "J", "L", "I")


# --- parameter sets -------------------------------------------------------------
def _qube_servo_2(damping: bool = False, model: str = "reduced") -> RotaryPendulumParams:
    # Quanser QUBE-Servo 2: qube2_rotpen_param.m and the QUBE-Servo 2 user manual.
    m = 0.024  # kg, pendulum mass (Quanser qube2_rotpen_param.m)
    Lp = 0.129  # m, pendulum length (same)
    mr = 0.095  # kg, arm mass (same)
    Lr = 0.085  # m, arm length (same)
    return RotaryPendulumParams(
        m=m,
        l=Lp / 2,  # pivot to centre of mass of a uniform rod
        J=m * Lp**2 / 12,  # uniform rod about its centre: 3.328e-5 kg m^2
        L=Lr,
        I=mr * Lr**2 / 3,  # uniform rod about its end (motor axis): 2.288e-4 kg m^2
        g=9.81,
        # Viscous damping identified on a real QUBE-Servo 2 (SimuRLacra, Muratore et al.,
        # pyrado/environments/pysim/quanser_qube.py). Quanser's older parameter file gives
        # 0.0015 / 0.0005, which would stop the free pendulum's swing in 2 J_p/Dp = 0.53 s
        # and keep Quanser's own 10 V energy swing-up from reaching upright (docs/model.md).
        Dr=5e-6 if damping else 0.0,  # N m s/rad, arm
        Dp=1e-6 if damping else 0.0,  # N m s/rad, pendulum
        model=model,
        name="qube-servo-2",
        u_rated=0.042 * 10.0 / 8.4,  # kt V/Rm at the recommended 10 V: 0.05 N m (manual)
    )


def _rotpen(damping: bool = False, model: str = "reduced") -> RotaryPendulumParams:
    # Quanser SRV02 + ROTPEN module: SRV02 / ROTPEN user manual.
    return RotaryPendulumParams(
        m=0.127,  # kg (ROTPEN manual)
        l=0.156,  # m, pivot to centre of mass (same)
        J=0.0012,  # kg m^2 about the centre of mass (same)
        L=0.216,  # m, arm length (same)
        I=9.98e-4 + 0.257 * 0.0619**2,  # = 1.98e-3 kg m^2 about the motor axis (from its table)
        g=9.81,
        Dr=0.0024 if damping else 0.0,  # Br, N m s/rad (same)
        Dp=0.0024 if damping else 0.0,  # Bp, N m s/rad (same)
        model=model,
        name="rotpen",
        # eta_g eta_m Kg kt V/Rm at 10 V: 0.90 * 0.69 * 70 * 7.68e-3 * 10 / 2.6 = 1.28 N m
        u_rated=0.90 * 0.69 * 70 * 7.68e-3 * 10.0 / 2.6,
    )


PLANT_PRESETS = {"qube-servo-2": _qube_servo_2, "rotpen": _rotpen}

# Scenario 1's fixed "uncertain plant" factors (the paper's Table 1 is lost; docs/model.md).
PAPER1_PERTURBATION = {"m": 1.25, "l": 0.80, "J": 1.30, "L": 1.20, "I": 0.75}


def plant_params(name: str = "qube-servo-2", *, damping: bool = False,
                 model: str = "reduced") -> RotaryPendulumParams:
    """Named rotary-pendulum parameter set (``qube-servo-2`` or ``rotpen``)."""
    try:
        factory = PLANT_PRESETS[name]
    except KeyError:
        raise ConfigError(f"plant: unknown rotary pendulum {name!r}; choose one of "
                          f"{', '.join(PLANT_PRESETS)}") from None
    return factory(damping, model)


# --- the physics, written once ------------------------------------------------------------------
def _accelerations_sc(th_dot, s, c, phi_dot, u, fd, m, l, J, L, I, g, Dr, Dp, K):
    """Accelerations (theta'', phi'') in closed form, eq. (61), given s = sin(phi), c = cos(phi).

    General K (reduced or rigid model) and viscous damping. Pure arithmetic on its
    arguments: the same source serves numpy arrays (with broadcasting) and, compiled by
    numba, scalars inside the simulation kernels (which share sin/cos with the normal form).
    """
    mlL = m * l * L
    Jp = J + m * l * l
    M11 = I + m * L * L + K * s * s
    M12 = mlL * c
    # right-hand sides without the input: P on the arm, Q on the pendulum (docs/model.md)
    P = -2.0 * K * s * c * th_dot * phi_dot + mlL * s * phi_dot * phi_dot - Dr * th_dot
    Q = fd + K * s * c * th_dot * th_dot + m * g * l * s - Dp * phi_dot
    det = Jp * M11 - M12 * M12  # = the paper's Delta for K = m l^2
    th_dd = (Jp * (P + u) - M12 * Q) / det  # f2 + b2 u   (eq. 61)
    phi_dd = (M11 * Q - M12 * (P + u)) / det  # f4 + b4 u (eq. 61)
    return th_dd, phi_dd


def _accelerations(th_dot, phi, phi_dot, u, fd, m, l, J, L, I, g, Dr, Dp, K):
    """Accelerations (theta'', phi'') of eq. (61) at pendulum angle phi."""
    return _accelerations_sc(th_dot, np.sin(phi), np.cos(phi), phi_dot, u, fd, m, l, J, L, I, g,
                             Dr, Dp, K)


pendulum_accelerations_sc = hook(_accelerations_sc)
_P = PACKED


@hook
def _rhs(t, x, u, fd, p, dx):
    """Compiled plant hook: x' of eq. (60) with the accelerations of eq. (61)."""
    phi = x[2]
    th_dd, phi_dd = pendulum_accelerations_sc(
        x[1], math.sin(phi), math.cos(phi), x[3], u, fd, p[_P.m], p[_P.l], p[_P.J], p[_P.L],
        p[_P.I], p[_P.g], p[_P.Dr], p[_P.Dp], p[_P.K])
    dx[0] = x[1]
    dx[1] = th_dd
    dx[2] = x[3]
    dx[3] = phi_dd


@register_kind
class RotaryPendulum(ManipulatorPlant):
    """The rotary pendulum plant in manipulator form, with one ``dynamics`` function.

    Every method takes states with extra leading batch axes, ``x.shape == (..., 4)``.
    """

    hooks = Hooks("plant", {"rhs": _rhs})
    kind = "rotary-pendulum"
    params_class = RotaryPendulumParams
    uncertain_fields = UNCERTAIN_FIELDS
    state_names = STATE_NAMES
    state_units = ("rad", "rad/s", "rad", "rad/s")
    angle_name = "phi"
    input_unit = "N·m"
    disturbance_name = "F_d"  # torque on the pendulum (N m)
    # Bryson's-rule maxima (Bryson & Ho 1975) of the LQR baseline: rad, rad/s, rad, rad/s
    lqr_x_max = (0.25, 5.0, 0.05, 2.0)

    def to_mjcf(self, eps: float = 1e-10) -> str:
        """MJCF of the slender rigid pendulum (``model="rigid"`` only; the reduced model of
        eq. 61 is not a rigid body). Joints theta (about the vertical motor axis) and phi
        (about the arm, sign chosen so that M12 = +m l L cos(phi)); the arm's mass sits on
        the motor axis with principal inertias (eps I, I, I), x along the arm; the
        pendulum's centre of mass at l along its length, inertias (J, J, eps J). The
        timestep is the placeholder ``__DT__``."""
        p = self.params
        if p.model != "rigid":
            raise ConfigError(f"model: MuJoCo can only match the rigid body; give "
                              f"model='rigid' (got {p.model!r}, the paper's eq. 61)")
        return f"""<mujoco model="rotary-pendulum">
  <compiler angle="radian"/>
  <option timestep="__DT__" integrator="RK4" gravity="0 0 {-p.g!r}"/>
  <worldbody>
    <body name="arm">
      <joint name="theta" type="hinge" axis="0 0 1" damping="{p.Dr!r}"/>
      <inertial pos="0 0 0" mass="{p.m!r}" diaginertia="{eps * p.I!r} {p.I!r} {p.I!r}"/>
      <body name="pendulum" pos="{p.L!r} 0 0">
        <joint name="phi" type="hinge" axis="-1 0 0" damping="{p.Dp!r}"/>
        <inertial pos="0 0 {p.l!r}" mass="{p.m!r}" diaginertia="{p.J!r} {p.J!r} {eps * p.J!r}"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="torque" joint="theta" gear="1" ctrllimited="false"/>
  </actuator>
</mujoco>
"""

    def mass_matrix(self, x) -> np.ndarray:
        """M(q) of eq. (1)-(3), shape (..., 2, 2)."""
        p = self.params
        x = self._check_x(x)
        s, c = np.sin(x[..., 2]), np.cos(x[..., 2])
        M = np.empty(x.shape[:-1] + (2, 2))
        M[..., 0, 0] = p.I + p.m * p.L**2 + p.K * s**2
        M[..., 0, 1] = M[..., 1, 0] = p.m * p.l * p.L * c
        M[..., 1, 1] = p.J + p.m * p.l**2
        return M

    def bias(self, x) -> np.ndarray:
        """h(q, q') (Coriolis, centrifugal, gravity, damping), shape (..., 2)."""
        p = self.params
        x = self._check_x(x)
        thd, ph, phd = x[..., 1], x[..., 2], x[..., 3]
        s, c = np.sin(ph), np.cos(ph)
        h = np.empty(x.shape[:-1] + (2,))
        h[..., 0] = 2 * p.K * s * c * thd * phd - p.m * p.l * p.L * s * phd**2 + p.Dr * thd
        h[..., 1] = -p.K * s * c * thd**2 - p.m * p.g * p.l * s + p.Dp * phd
        return h

    def potential(self, x) -> np.ndarray:
        """V = m g l cos(phi) (J)."""
        return self.params.mgl * np.cos(self._check_x(x)[..., 2])

    def accelerations(self, x, u, fd):
        """(theta'', phi'') of eq. (61): the arithmetic the compiled hook is built from."""
        return _accelerations(x[..., 1], x[..., 2], x[..., 3], u, fd, *self.params.as_array())


# --- registry entries: parameter sets, scenarios, design data ------------------------------------
PAPER_X0 = (-math.pi / 4, 0.0, math.pi / 3, 0.0)  # Section 4 of the paper
_PAPER1 = tuple(PAPER1_PERTURBATION.items())
SCENARIOS = {
    s.name: s
    for s in (
        Scenario("paper-1", "uncertain plant, no disturbance (paper scenario 1)", PAPER_X0,
                 perturbation=_PAPER1),
        Scenario("paper-2", "uncertain plant, F_d = 0.2 mgl sin 2t (paper scenario 2, scaled)",
                 PAPER_X0, perturbation=_PAPER1, disturbance_rel=0.2),
        Scenario("paper-2-literal", "uncertain plant, F_d = 1 N m sin 2t (the paper's literal "
                 "amplitude)", PAPER_X0, perturbation=_PAPER1, disturbance_abs=1.0),
        Scenario("near-upright", "uncertain plant, phi(0) = 0.2 rad (the robust case)",
                 (0.0, 0.0, 0.2, 0.0), perturbation=_PAPER1),
        Scenario("tilted", "uncertain plant, at rest with phi(0) = 0.5 rad (a start LQR rarely "
                 "catches within the amplifier's limit)", (0.0, 0.0, 0.5, 0.0),
                 perturbation=_PAPER1),
        Scenario("swing-up", "nominal plant hanging at rest (phi = pi): energy swing-up, "
                 "then the controller catches it", (0.0, 0.0, math.pi, 0.0), swing_up=True),
    )
}

register_params_type(RotaryPendulumParams, RotaryPendulum)

# what differs between two units (the rig loop's spread)
QUBE_RIG_SPREAD = (
    *MOTOR_SPREAD,
    RigRange("plant", "Dr", 5e-6, 1.5e-3, mode="value", law="log-uniform",
             source="arm damping, N m s/rad: 5e-6 identified on a real QUBE-Servo 2 "
                    "(SimuRLacra), 2.7e-4 (gym_brt), 1.5e-3 (Quanser's qube2_rotpen_param.m)"),
    RigRange("plant", "Dp", 1e-6, 5e-5, mode="value", law="log-uniform",
             source="pendulum damping, N m s/rad: 1e-6 identified (SimuRLacra), 5e-5 "
                    "(gym_brt); Quanser's 5e-4 would stop the free swing in 0.53 s"),
    RigRange("plant", "I", 0.25, 1.0, law="log-uniform",
             source="the arm's inertia about the motor axis: Quanser's own file gives "
                    "mr L^2/12 (a quarter of the uniform rod's mr L^2/3, the nominal here; "
                    "docs/model.md)"),
)
ROTPEN_RIG_SPREAD = (
    *MOTOR_SPREAD,
    RigRange("plant", "Dr", 0.5, 2.0, law="log-uniform",
             source="arm damping Br = 0.0024 (SRV02 / ROTPEN manual) within a factor 2: an "
                    "estimate, no second identification is published"),
    RigRange("plant", "Dp", 0.5, 2.0, law="log-uniform",
             source="pendulum damping Bp = 0.0024 (same manual) within a factor 2: an "
                    "estimate"),
)

# the uncertainty set the default design of the QUBE was tuned for (docs/robustness.md)
ROBUST_SET_QUBE = {"spread": 0.2,
                   "distribution": "each of m, l, J, L, I times an independent factor uniform "
                                   "in [0.8, 1.2]",
                   "scenarios": ("near-upright", "paper-1"),
                   "how": "the earlier gains with the estimator of a; checked on 300 draws "
                          "(seed 1) against tune --robust (100 draws, seed 0)"}
register_plant(PlantEntry(
    name="qube-servo-2", description="Quanser QUBE-Servo 2 rotary pendulum (default)",
    plant_class=RotaryPendulum, make=_qube_servo_2, scenarios=SCENARIOS,
    reproduce_scenarios=("paper-1", "paper-2", "near-upright"),
    # linear-analog poles (1/s) of the repaired design: beta = (3, 12, 48, 192), and the
    # estimator of a (docs/robustness.md), which makes it robust to the uncertainty of
    # ROBUST_SET_QUBE; `tune --robust --a-estimator 50` found no significantly better gains
    tuned_poles=(-125.34583934290603, -50.69732926226456, -11.361545240781233,
                 -4.595286154048145),
    tuned_gamma=1e-4, tuned_a_estimator=50.0, designed_for=ROBUST_SET_QUBE,
    # the earlier default, tuned on the nominal plant: beta = (3, 12, 48, 192)
    nominal_tuned_poles=(-125.34583934290603, -50.69732926226456, -11.361545240781233,
                         -4.595286154048145),
    nominal_tuned_gamma=1e-4, options=("model",),
    # direct drive: Rm = 8.4 ohm, kt = km = 0.042 (qube2_rotpen_param.m), +-10 V recommended
    # (QUBE-Servo 2 manual); 2048 counts/rev on both encoders (same manual)
    motor=MotorParams(Rm=8.4, kt=0.042, km=0.042, v_max=10.0, name="qube-servo-2"),
    encoder_resolution=(2 * math.pi / 2048, 2 * math.pi / 2048),
    # `python examples/hardware_sweep.py --plant qube-servo-2`: balances 40/40 sampled plants
    # near upright under the realistic loop at 500 Hz, and the nominal plant after the
    # swing-up (24/40 sampled plants from hanging); the tuned gains balance none
    hardware_poles=tuple(-1.5 * 3.0**k for k in (3, 2, 1, 0)),
    rig_spread=QUBE_RIG_SPREAD,
    source="Quanser qube2_rotpen_param.m and the QUBE-Servo 2 user manual"))
register_plant(PlantEntry(
    name="rotpen", description="Quanser SRV02 + ROTPEN rotary pendulum",
    plant_class=RotaryPendulum, make=_rotpen, scenarios=SCENARIOS,
    reproduce_scenarios=("paper-1", "paper-2", "near-upright"),
    # the default, robust: `underact tune near-upright paper-1 --plant rotpen --robust
    # --plants 100 --budget 24 --seed 0 --a-estimator 50` (lambda, spread, Gamma, a_factor
    # below, as found); on 300 other draws it settles 300 and 296 where the earlier gains
    # with the same estimator settle 300 and 270 (docs/robustness.md)
    tuned_poles=tuple(-5.36690998413933 * 2.5582889302619467**k for k in (3, 2, 1, 0)),
    tuned_gamma=0.00013858316293787216, tuned_a_factor=1.4113014037738343,
    # the earlier default, tuned on the nominal plant: beta = (1.5, 6, 18, 48)
    nominal_tuned_poles=(-19.28867029 + 10.60164067j, -19.28867029 - 10.60164067j,
                         -7.190312475864592, -2.232346938055109),
    nominal_tuned_gamma=1e-4, options=("model",), tuned_a_estimator=50.0,
    designed_for={"spread": 0.2, "distribution": "each of m, l, J, L, I times an independent "
                  "factor uniform in [0.8, 1.2]", "scenarios": ("near-upright", "paper-1"),
                  "how": "tune --robust with the estimator of a on 100 draws (seed 0), "
                         "checked on 300 others (seed 1)"},
    # SRV02: Rm = 2.6 ohm, kt = km = 7.68e-3, Kg = 70, eta_g = 0.90, eta_m = 0.69 (SRV02 /
    # ROTPEN manual), +-10 V; 4096 counts/rev on both encoders (SRV02 manual)
    motor=MotorParams(Rm=2.6, kt=7.68e-3, km=7.68e-3, v_max=10.0, Kg=70.0, eta_g=0.90,
                      eta_m=0.69, name="srv02"),
    encoder_resolution=(2 * math.pi / 4096, 2 * math.pi / 4096),
    # `python examples/hardware_sweep.py --plant rotpen`: 40/40 under the realistic loop
    hardware_poles=tuple(-1.0 * 3.0**k for k in (3, 2, 1, 0)),
    rig_spread=ROTPEN_RIG_SPREAD,
    source="Quanser SRV02 / ROTPEN user manual"))
