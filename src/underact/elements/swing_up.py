"""Energy swing-up and a catch: the pendulum is pumped up from hanging, and the balancing
controller takes over inside a catch region, with hysteresis.

In charge (mode 0), the element drives the plant itself with the energy law of Quanser's
QUBE examples, written for a torque or force:

    u = sat(k_e (E - E_r) sign(q_u' cos q_u), u_max),   E = J_p q_u'^2 / 2 + m g l (cos q_u - 1)

(q_u = 0 upright, so E = 0 is the upright at rest and -2 m g l the hanging rest; J_p is the
pendulum's inertia about its pivot, J + m l^2). J_p and m g l are the nominal plant's: on a
unit whose pendulum, damping or motor differ, E = E_r is not the true upright, and the
pendulum settles into a swing that turns around short of it, where the energy pumped in
per swing equals what the damping takes. With ``adapt`` > 0 (a deviation from Quanser's
law) the target learns from each such turnaround: at an apex in the upper half (q_u' changes
sign with cos q_u > 0) while the swing-up is in charge,

    E_r <- min(E_r + adapt m g l (1 - cos q_apex), E_r(0) + adapt_cap m g l),

integral action on the apex's shortfall, so the swing reaches the upright where the catch
takes it (docs/hardware.md, measured). A push from the arm changes the pendulum's
energy at the rate -m l L cos(q_u) q_u' q_a'' (rotary pendulum; the cart-pole likewise),
so this sign pumps energy in while E < E_r and out above it. From exactly at rest, where
the law gives 0, the element pushes with +u_max until the pendulum moves.

The energy law ignores the arm. A pendulum knocked over while balancing leaves the arm
spinning (the balancing law chased it), and at 20-30 rad/s the centrifugal torque on the
pendulum, about m l^2 q_a'^2 sin q_u cos q_u, is larger than m g l: the law then pumps
against it in a steady swing that never reaches the upright. With ``arm_brake`` > 0 (a
deviation from Quanser's law) the element first stops the arm: once |q_a'| >
``arm_rate``, or when a catch is lost with |q_a'| > ``arm_rest``, it applies
u = sat(-arm_brake q_a', u_max) until |q_a'| < ``arm_rest``, then pumps again (no apex
adaptation while braking).

The balancing controller rests (its law is not evaluated and its state is held) while
the swing-up is in charge, so the run does not stop at |q_u| = pi/2. At a sample instant
the element hands over (mode 1) once |q_u| < ``catch_in``, and takes charge again if
|q_u| > ``catch_out`` (> catch_in: the hysteresis). It reads the plant's true state, with
q_u wrapped to [-pi, pi]: every upright 2 pi k is the same equilibrium, and a pendulum that
goes over the top is caught at the upright it reaches. The loop then shows the controller,
the domain checks and the observers q_u wrapped likewise (``wraps_angle``; the kernel's
``wrap``). It logs the first catch time and up to eight switch times (``columns``:
``catch_time_s``, ``switches``, ``switch_times_s``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..parts import Hooks, check_real, hook, layout, pack_values, wrap_pi
from ..registry import register_kind

__all__ = ["SwingUpCatch", "swing_up_for", "scenario_elements", "has_swing_up",
           "swing_up_elements"]

_P = layout("SwingUp", ("J_p", "mgl", "k_e", "E_r", "u_max", "catch_in", "catch_out", "iu",
                        "ivu", "adapt", "adapt_cap", "iva", "arm_rate", "arm_rest", "arm_brake"))
_N_LOG = 8  # switch times kept
# discrete state: [mode, n_switches, first catch time, switch times (8), the energy target
# E_r (adapted), q_u' at the last sample, the arm brake (1: braking)]
_D_ER = 3 + _N_LOG
_D_QD = _D_ER + 1
_D_BR = _D_QD + 1


@hook
def _sample(k, t, u, x, c, d, p):  # noqa: C901 (a compiled hook: one function, one piece of machine code)
    q = wrap_pi(x[int(p[_P.iu])])
    qd = x[int(p[_P.ivu])]
    w = abs(x[int(p[_P.iva])])
    if d[0] == 0.0:
        if p[_P.arm_brake] > 0.0:  # the arm brake's hysteresis (module doc)
            if d[_D_BR] == 0.0 and w > p[_P.arm_rate]:
                d[_D_BR] = 1.0
            elif d[_D_BR] != 0.0 and w < p[_P.arm_rest]:
                d[_D_BR] = 0.0
        if d[_D_BR] == 0.0 and p[_P.adapt] > 0.0 and qd * d[_D_QD] < 0.0 and math.cos(q) > 0.0:
            # an apex short of the upright: raise the target by the shortfall (module doc)
            e = d[_D_ER] + p[_P.adapt] * p[_P.mgl] * (1.0 - math.cos(q))
            cap = p[_P.E_r] + p[_P.adapt_cap] * p[_P.mgl]
            d[_D_ER] = cap if e > cap else e
        if qd != 0.0:
            d[_D_QD] = qd
        if abs(q) < p[_P.catch_in]:
            d[0] = 1.0
            n = int(d[1])
            if n < _N_LOG:
                d[3 + n] = t
            if n == 0:  # the first switch is the first catch (the swing-up starts in charge)
                d[2] = t
            d[1] = n + 1
    elif abs(q) > p[_P.catch_out]:
        d[0] = 0.0
        if p[_P.arm_brake] > 0.0 and w > p[_P.arm_rest]:
            d[_D_BR] = 1.0  # a lost catch leaves the arm moving: stop it first
        n = int(d[1])
        if n < _N_LOG:
            d[3 + n] = t
        d[1] = n + 1


@hook
def _apply(t, u, x, c, d, p, dc):
    if d[0] != 0.0:
        return u, 0.0
    um = p[_P.u_max]
    if d[_D_BR] != 0.0:  # braking the arm (module doc)
        v = -p[_P.arm_brake] * x[int(p[_P.iva])]
    else:
        q = x[int(p[_P.iu])]
        qd = x[int(p[_P.ivu])]
        e = 0.5 * p[_P.J_p] * qd * qd + p[_P.mgl] * (math.cos(q) - 1.0)
        s = qd * math.cos(q)
        if s == 0.0:
            return um, 0.0  # at rest: a push starts the swing
        v = p[_P.k_e] * (e - d[_D_ER]) * (1.0 if s > 0.0 else -1.0)
    if v > um:
        v = um
    elif v < -um:
        v = -um
    return v, 0.0


@register_kind
@dataclass(frozen=True)
class SwingUpCatch:
    """The swing-up and the catch (see the module docstring). ``J_p`` (kg m^2) and ``mgl``
    (N m) of the nominal pendulum, ``k_e`` (input units per J), ``E_r`` (J, default 0: the
    upright), ``u_max`` (input units), the catch angles (rad), the arm brake's speeds (rad/s)
    and gain (input units per rad/s; 0, the default, is no brake); the unactuated angle and
    its velocity at state indices 2 and 3, the actuated velocity at index 1."""

    J_p: float
    mgl: float
    k_e: float
    u_max: float
    E_r: float = 0.0
    catch_in: float = 0.3
    catch_out: float = 0.6
    adapt: float = 0.0  # gain of the apex adaptation of E_r (0: Quanser's fixed target)
    adapt_cap: float = 0.5  # the most E_r may rise, in units of m g l
    arm_rate: float = 20.0  # rad/s: an arm faster than this is braked first
    arm_rest: float = 1.0  # rad/s: the brake lets go below this arm speed
    arm_brake: float = 0.0  # the brake's gain, input units per rad/s (0: no brake)
    hooks = Hooks("element", {"sample": _sample, "apply": _apply})
    kind = "swing-up-catch"
    n_continuous = 0
    n_discrete = _D_BR + 1
    gates_controller = True
    wraps_angle = 2  # the controller and the observers see q_u (index 2) wrapped

    def __post_init__(self) -> None:
        for f in ("J_p", "mgl", "k_e", "u_max"):
            check_real("swing-up ", f, getattr(self, f), lo=0.0, lo_open=True)
        check_real("swing-up ", "E_r", self.E_r)
        check_real("swing-up ", "catch_in", self.catch_in, lo=0.0, lo_open=True,
                   hi=math.pi / 2)
        check_real("swing-up ", "catch_out", self.catch_out, lo=0.0, lo_open=True,
                   hi=math.pi / 2)
        check_real("swing-up ", "adapt", self.adapt, lo=0.0, hi=2.0)
        check_real("swing-up ", "adapt_cap", self.adapt_cap, lo=0.0, hi=2.0)
        check_real("swing-up ", "arm_brake", self.arm_brake, lo=0.0)
        check_real("swing-up ", "arm_rest", self.arm_rest, lo=0.0, lo_open=True)
        check_real("swing-up ", "arm_rate", self.arm_rate, lo=0.0, lo_open=True)
        if not self.arm_rate > self.arm_rest:
            raise ConfigError(f"swing-up arm_rate: must exceed arm_rest ({self.arm_rest:g} "
                              f"rad/s) for hysteresis, got {self.arm_rate!r}")
        if not self.catch_out > self.catch_in:
            raise ConfigError(f"swing-up catch_out: must exceed catch_in ({self.catch_in:g} "
                              f"rad) for hysteresis, got {self.catch_out!r}")

    def packed(self, *, dt: float) -> np.ndarray:
        """The law's constants and the catch angles (``dt`` is not used)."""
        return pack_values(_P, {"J_p": self.J_p, "mgl": self.mgl, "k_e": self.k_e,
                                "E_r": self.E_r, "u_max": self.u_max,
                                "catch_in": self.catch_in, "catch_out": self.catch_out,
                                "iu": 2.0, "ivu": 3.0, "adapt": self.adapt,
                                "adapt_cap": self.adapt_cap, "iva": 1.0,
                                "arm_rate": self.arm_rate,
                                "arm_rest": self.arm_rest, "arm_brake": self.arm_brake})

    def initial_discrete(self) -> np.ndarray:
        """Swing-up in charge, no switch yet, no catch (NaN), the target E_r."""
        d = np.zeros(self.n_discrete)
        d[2] = math.nan
        d[3:_D_ER] = math.nan
        d[_D_ER] = self.E_r
        return d

    def columns(self, d) -> dict:
        """``catch_time_s`` (NaN: never caught), ``switches`` and ``switch_times_s`` (the
        first eight), ``balancing_at_end``."""
        n = int(d[1])
        return {"catch_time_s": float(d[2]), "switches": n,
                "switch_times_s": [float(v) for v in d[3:3 + min(n, _N_LOG)]],
                "balancing_at_end": bool(d[0] != 0.0),
                "swing_up_target_mgl": float(d[_D_ER]) / self.mgl}

    def energy(self, x) -> np.ndarray:
        """E of the module docstring at states x (..., 4)."""
        x = np.asarray(x, float)
        return 0.5 * self.J_p * x[..., 3] ** 2 + self.mgl * (np.cos(x[..., 2]) - 1.0)

    def to_dict(self) -> dict:
        """``kind`` and every field: what :meth:`from_dict` reads."""
        return {"kind": self.kind, "J_p": self.J_p, "mgl": self.mgl, "k_e": self.k_e,
                "u_max": self.u_max, "E_r": self.E_r, "catch_in": self.catch_in,
                "catch_out": self.catch_out, "adapt": self.adapt, "adapt_cap": self.adapt_cap,
                "arm_rate": self.arm_rate, "arm_rest": self.arm_rest,
                "arm_brake": self.arm_brake}

    @classmethod
    def from_dict(cls, d: dict, nominal=None) -> SwingUpCatch:
        """The element of :meth:`to_dict` (``nominal`` is not used)."""
        return cls(**{k: v for k, v in d.items() if k != "kind"})


def swing_up_for(nominal, u_max: float, *, saturate_below: float = 0.2, adapt: float = 0.5,
                 arm_rate: float = 20.0, arm_rest: float = 1.0, arm_brake: float | None = None,
                 **kw) -> SwingUpCatch:
    """The swing-up for a plant's nominal parameters (J, m, l, g): J_p = J + m l^2, and
    k_e so that the push saturates while |E - E_r| > ``saturate_below`` m g l; the target
    adapts from each apex with gain ``adapt`` (0.5, chosen on the QUBE's rig draws of seed
    0: 100 of 100 caught and held, against 34 of 40 with 0; docs/hardware.md). An arm
    faster than ``arm_rate`` (20 rad/s; the QUBE's swing-up from hanging reaches 15) is
    braked with gain ``arm_brake`` (default u_max per rad/s: full push from 1 rad/s) until
    it is slower than ``arm_rest`` (1 rad/s): chosen on the QUBE rig suite's pulses of seed
    0 (docs/hardware.md)."""
    J_p = nominal.J + nominal.m * nominal.l ** 2
    mgl = nominal.m * nominal.g * nominal.l
    return SwingUpCatch(J_p=J_p, mgl=mgl, k_e=u_max / (saturate_below * mgl), u_max=u_max,
                        adapt=adapt, arm_rate=arm_rate, arm_rest=arm_rest,
                        arm_brake=u_max if arm_brake is None else arm_brake, **kw)


def has_swing_up(entry) -> bool:
    """Whether a plant entry has a swing-up (a scenario that starts with one)."""
    return any(sc.swing_up for sc in entry.scenarios.values())


def swing_up_elements(entry, nominal, owner: str) -> tuple:
    """The swing-up and catch at the plant's motor stall torque, for ``nominal``; a
    ConfigError naming ``owner`` if the plant names no motor."""
    if entry.motor is None:
        raise ConfigError(f"{owner}: the swing-up needs the plant's motor (its stall torque); "
                          f"{entry.name} names none")
    return (swing_up_for(nominal, u_max=entry.motor.stall),)


def scenario_elements(scenario, entry, nominal) -> tuple:
    """The elements a scenario brings: for a ``swing_up`` scenario the swing-up and catch at
    the plant's motor stall torque (a ConfigError if the plant names no motor); else none."""
    if not scenario.swing_up:
        return ()
    return swing_up_elements(entry, nominal, f"scenario {scenario.name}")
