"""A DC motor and its amplifier between the controller's force or torque command and the plant.

The controller asks for a generalised force ``u_cmd`` on the actuated coordinate (N m on a
rotary arm, N on a cart). The element converts it to volts through the *nominal* motor
model, clips the volts to the amplifier's ``+-v_max``, and the *true* motor turns volts into
the force the plant gets, back-EMF included (the armature inductance is neglected: its time
constant, L/R ~ 1e-4 s, is below a sample period):

    u = k_u (V - k_e q_a'),    k_u = eta_g eta_m K_g k_t / (R_m r),    k_e = K_g k_m / r

with gear ratio ``K_g``, gearbox and motor efficiencies ``eta_g``, ``eta_m``, torque and
back-EMF constants ``k_t``, ``k_m``, armature resistance ``R_m`` and ``r`` the pinion radius
of a linear drive (1 for a rotary one). The command is

    V_cmd = u_cmd / k_u_nom + k_e_nom q_a'     (the back-EMF compensated; ``compensate_emf``)

so with the nominal motor equal to the true one and no clipping, u = u_cmd exactly. The
back-EMF acts as viscous damping k_u k_e on q_a whenever the compensation is off or the
amplifier clips. ``flag`` is 1 while the amplifier clips (the ``saturated_fraction``
observer). The velocity the compensation uses is the plant's q_a' (an ideal tachometer);
the sensor models of a sampled loop give the controller its estimate instead.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from ..errors import ConfigError
from ..parts import Hooks, check_real, hook, layout, pack_values
from ..registry import register_kind
from .base import NoDiscreteState, no_sample

__all__ = ["MotorParams", "DCMotor"]


@dataclass(frozen=True)
class MotorParams:
    """A DC motor with gearbox and amplifier (SI units); ``r`` = 1 for a rotary output."""

    Rm: float  # ohm, armature resistance
    kt: float  # N m/A, torque constant
    km: float  # V s/rad, back-EMF constant
    v_max: float = 10.0  # V, amplifier limit
    Kg: float = 1.0  # gear ratio
    eta_g: float = 1.0  # gearbox efficiency
    eta_m: float = 1.0  # motor efficiency
    r: float = 1.0  # m, pinion radius of a linear drive (1: rotary output)
    name: str = "custom"

    def __post_init__(self) -> None:
        for f in ("Rm", "kt", "km", "v_max", "Kg", "r"):
            check_real("motor ", f, getattr(self, f), lo=0.0, lo_open=True)
        for f in ("eta_g", "eta_m"):
            check_real("motor ", f, getattr(self, f), lo=0.0, lo_open=True, hi=1.0)

    @property
    def force_per_volt(self) -> float:
        """k_u = eta_g eta_m K_g k_t / (R_m r): output force or torque per volt at rest."""
        return self.eta_g * self.eta_m * self.Kg * self.kt / (self.Rm * self.r)

    @property
    def emf_per_speed(self) -> float:
        """k_e = K_g k_m / r: back-EMF (V) per unit output speed (rad/s or m/s)."""
        return self.Kg * self.km / self.r

    @property
    def stall(self) -> float:
        """The largest output force or torque at rest: k_u v_max."""
        return self.force_per_volt * self.v_max

    def perturbed(self, **factors: float) -> MotorParams:
        """A copy with fields multiplied by the given factors (e.g. ``Rm=1.1``)."""
        for k, v in factors.items():
            if k not in ("Rm", "kt", "km", "Kg", "eta_g", "eta_m", "r"):
                raise ConfigError(f"motor perturbed: unknown field {k!r}")
            check_real("motor perturbed: factor for ", k, v, lo=0.0, lo_open=True)
        return replace(self, **{k: getattr(self, k) * v for k, v in factors.items()},
                       name=f"{self.name} (perturbed)")

    def to_dict(self) -> dict:
        """Every field by name."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


_P = layout("DCMotor", ("k_u_nom", "k_e_nom", "k_u", "k_e", "v_max", "compensate", "iv"))


@hook
def _volts(u, qd, p):
    """The amplifier's command for force or torque ``u`` at speed ``qd``: (volts, flag),
    u / k_u + k_e qd through the nominal motor (the back-EMF compensated), clipped to
    +-v_max (flag 1 where it clips). An exported controller runs this on its velocity
    estimate."""
    v = u / p[_P.k_u_nom]
    if p[_P.compensate] != 0.0:
        v += p[_P.k_e_nom] * qd
    flag = 0.0
    vm = p[_P.v_max]
    if v > vm:
        v = vm
        flag = 1.0
    elif v < -vm:
        v = -vm
        flag = 1.0
    return v, flag


@hook
def _apply(t, u, x, c, d, p, dc):
    qd = x[int(p[_P.iv])]
    v, flag = _volts(u, qd, p)
    return p[_P.k_u] * (v - p[_P.k_e] * qd), flag


@register_kind
@dataclass(frozen=True)
class DCMotor(NoDiscreteState):
    """The motor element: ``true`` drives the plant, ``nominal`` (default: ``true``) converts
    the command; ``velocity_index``: q_a' in the plant state (1 for the built-in plants)."""

    true: MotorParams
    nominal: MotorParams | None = None
    compensate_emf: bool = True
    velocity_index: int = 1
    hooks = Hooks("element", {"sample": no_sample, "apply": _apply})
    kind = "dc-motor"

    def __post_init__(self) -> None:
        if not isinstance(self.true, MotorParams):
            raise ConfigError(f"motor true: expected MotorParams, got {type(self.true).__name__}")
        if self.nominal is None:
            object.__setattr__(self, "nominal", self.true)
        elif not isinstance(self.nominal, MotorParams):
            raise ConfigError(f"motor nominal: expected MotorParams, got "
                              f"{type(self.nominal).__name__}")
        if not (isinstance(self.velocity_index, int) and self.velocity_index >= 0):
            raise ConfigError(f"motor velocity_index: must be an integer >= 0, got "
                              f"{self.velocity_index!r}")

    def packed(self, *, dt: float) -> np.ndarray:
        """The nominal and true gains, the limit and the options (``dt`` is not used)."""
        n, t = self.nominal, self.true
        return pack_values(_P, {"k_u_nom": n.force_per_volt, "k_e_nom": n.emf_per_speed,
                                "k_u": t.force_per_volt, "k_e": t.emf_per_speed,
                                "v_max": t.v_max,
                                "compensate": 1.0 if self.compensate_emf else 0.0,
                                "iv": float(self.velocity_index)})

    def volts(self, u, qa_dot) -> np.ndarray:
        """The amplifier's output that gave plant input ``u`` at speed ``qa_dot`` (inverting
        the true motor): V = u / k_u + k_e q_a'."""
        t = self.true
        return np.asarray(u, float) / t.force_per_volt + t.emf_per_speed * np.asarray(qa_dot,
                                                                                       float)

    def to_dict(self) -> dict:
        """``kind``, both motors and the options: what :meth:`from_dict` reads."""
        return {"kind": self.kind, "true": self.true.to_dict(),
                "nominal": self.nominal.to_dict(), "compensate_emf": self.compensate_emf,
                "velocity_index": self.velocity_index}

    @classmethod
    def from_dict(cls, d: dict, nominal=None) -> DCMotor:
        """The motor of :meth:`to_dict` (``nominal`` is not used)."""
        return cls(true=MotorParams(**d["true"]), nominal=MotorParams(**d["nominal"]),
                   compensate_emf=bool(d["compensate_emf"]),
                   velocity_index=int(d["velocity_index"]))

