"""The standard metrics of a run, each an observer (a compiled accumulator).

==================  ==========================================================================
observer            columns
==================  ==========================================================================
Settling            ``settled``, ``settling_time_s``: every position |q_i| < tol from the
                    settling time to the end, for at least ``hold`` seconds; optional early
                    stop once that holds
PeakAbsInput        ``peak_abs_u``: max |u| at the plant's input (up to a divergence)
ControlEnergy       ``control_energy``: the trapezoid integral of u^2 over every step
ISE                 ``ise_<state>``: the integral of each position squared
Residual            ``residual_<state>``: max |position| over the last ``window`` seconds
SaturatedFraction   ``saturated_fraction``: the fraction of the run with an element limiting
==================  ==========================================================================

A position the loop treats as an angle on the circle (``ObserverContext.periodic_indices``:
the pendulum of a swing-up, caught at whichever upright it reaches) is judged wrapped to
[-pi, pi]: 2 pi is upright.

A quantity a run did not measure is NaN: the integrals and residuals of a diverged run,
the residuals of a run stopped early, the settling time of a run that did not settle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from ..parts import Hooks, check_real, hook, wrap_pi
from ..registry import register_kind

__all__ = ["ObserverBase", "Settling", "PeakAbsInput", "ControlEnergy", "ISE", "Residual",
           "SaturatedFraction",
           "default_observers", "ObserverContext"]

NAN = math.nan


@dataclass(frozen=True)
class ObserverContext:
    """What an observer may know when it is packed: the step, the horizon, the plant type."""

    dt: float
    t_final: float
    state_names: tuple
    position_indices: tuple
    # positions judged on the circle (wrapped to [-pi, pi]): the angle of a pendulum that a
    # gating element catches at any upright (docs/hardware.md); () = none
    periodic_indices: tuple = ()

    def positions(self) -> list:
        """The positions' indices in X, then a flag per position (1: wrapped), as packed."""
        idx = self.position_indices
        return [*idx, *(1.0 if i in self.periodic_indices else 0.0 for i in idx)]


class ObserverBase:
    """Defaults of an observer dataclass: no parameters, the accumulator size from its
    initial values, and a configuration of its fields (saved with each run)."""

    kind = "observer"

    def n_acc(self, ctx) -> int:
        """Number of accumulators: ``len(initial(ctx))``."""
        return len(self.initial(ctx))

    def packed(self, ctx) -> np.ndarray:
        """No parameters: an empty array."""
        return np.zeros(0)

    def to_dict(self) -> dict:
        """``kind`` and every dataclass field: what :meth:`from_dict` reads."""
        return {"kind": self.kind, **{f.name: getattr(self, f.name) for f in fields(self)}}

    @classmethod
    def from_dict(cls, d, nominal=None):
        """The observer of :meth:`to_dict` (``nominal`` is not used)."""
        return cls(**{k: v for k, v in d.items() if k != "kind"})


@hook
def _position(X, p, base, n, j):
    """Position j of X by the packed layout p[base:]: n indices, then n wrap flags
    (ObserverContext.positions)."""
    v = X[int(p[base + j])]
    if p[base + n + j] != 0.0:
        return wrap_pi(v)
    return v


# --- settling -----------------------------------------------------------------------------------
@hook
def _settle_exceeds(p, X):
    n = int(p[3])
    for j in range(n):
        if abs(_position(X, p, 4, n, j)) >= p[0]:
            return True
    return False


@hook
def _settle_start(acc, p, t, X, u, u_cmd, flag):
    acc[0] = 0.0 if _settle_exceeds(p, X) else -1.0  # time of the last exceedance


@hook
def _settle_update(acc, p, t, dt, X, u, u_cmd, flag):
    if _settle_exceeds(p, X):
        acc[0] = t
    if p[2] > 0.0:  # stop early once settled for `hold`
        settled_from = acc[0] + dt if acc[0] >= 0.0 else 0.0
        return t - settled_from >= p[1] - 0.5 * dt
    return False


@register_kind
@dataclass(frozen=True)
class Settling(ObserverBase):
    """Settling of every position coordinate into |q| < tol, held for ``hold`` seconds."""

    tol: float = 1e-3  # rad (m for a cart)
    hold: float = 1.0  # s
    stop_early: bool = False
    hooks = Hooks("observer", {"start": _settle_start, "update": _settle_update})
    kind = "settling"

    def __post_init__(self) -> None:
        check_real("", "settle_tol", self.tol, lo=0.0, lo_open=True)
        check_real("", "settle_hold", self.hold, lo=0.0)

    def packed(self, ctx) -> np.ndarray:
        """[tol, hold (s), stop early (1 or 0), number of positions, their indices in X, a
        wrap flag per position]."""
        return np.array([self.tol, self.hold, 1.0 if self.stop_early else 0.0,
                         len(ctx.position_indices), *ctx.positions()], dtype=np.float64)

    def initial(self, ctx) -> np.ndarray:
        """[time of the last step with a position outside the band], -1 while there is none."""
        return np.array([-1.0])

    def columns(self, acc, run) -> dict:
        """``settled`` (not diverged, and inside the band for at least ``hold`` s up to the
        end of the run) and ``settling_time_s`` (one step after the last exceedance, 0 if there
        was none; NaN unless settled)."""
        last = acc[0]
        settling_time = 0.0 if last < 0 else last + run.dt
        horizon = run.t_reached if run.stopped_early else run.t_end
        settled = (not run.diverged) and (horizon - settling_time >= self.hold - 0.5 * run.dt)
        return {"settled": bool(settled),
                "settling_time_s": float(settling_time) if settled else NAN}



# --- peak |u| -----------------------------------------------------------------------------------
@hook
def _peak_start(acc, p, t, X, u, u_cmd, flag):
    acc[0] = abs(u)


@hook
def _peak_update(acc, p, t, dt, X, u, u_cmd, flag):
    au = abs(u)
    if au > acc[0]:
        acc[0] = au
    return False


@register_kind
@dataclass(frozen=True)
class PeakAbsInput(ObserverBase):
    """max |u| at the plant's input over every step (up to a divergence, if any)."""

    hooks = Hooks("observer", {"start": _peak_start, "update": _peak_update})
    kind = "peak-abs-u"

    def initial(self, ctx) -> np.ndarray:
        """[max |u| so far]."""
        return np.zeros(1)

    def columns(self, acc, run) -> dict:
        """``peak_abs_u``, in the plant's input unit."""
        return {"peak_abs_u": float(acc[0])}



# --- control energy -----------------------------------------------------------------------------
@hook
def _energy_start(acc, p, t, X, u, u_cmd, flag):
    acc[0] = 0.0
    acc[1] = u


@hook
def _energy_update(acc, p, t, dt, X, u, u_cmd, flag):
    acc[0] += 0.5 * dt * (acc[1] * acc[1] + u * u)  # trapezoid of u^2
    acc[1] = u
    return False


@register_kind
@dataclass(frozen=True)
class ControlEnergy(ObserverBase):
    """The integral of u^2 dt (trapezoid over every step); NaN for a diverged run."""

    hooks = Hooks("observer", {"start": _energy_start, "update": _energy_update})
    kind = "control-energy"

    def initial(self, ctx) -> np.ndarray:
        """[integral of u^2 so far, u at the last step]."""
        return np.zeros(2)

    def columns(self, acc, run) -> dict:
        """``control_energy`` (input unit squared times s); NaN for a diverged run."""
        return {"control_energy": NAN if run.diverged else float(acc[0])}



# --- integral of squared positions --------------------------------------------------------------
@hook
def _ise_start(acc, p, t, X, u, u_cmd, flag):
    for j in range(int(p[0])):
        acc[j] = 0.0


@hook
def _ise_update(acc, p, t, dt, X, u, u_cmd, flag):
    n = int(p[0])
    for j in range(n):
        v = _position(X, p, 1, n, j)
        acc[j] += dt * v * v
    return False


@register_kind
@dataclass(frozen=True)
class ISE(ObserverBase):
    """The integral of each position coordinate squared; NaN for a diverged run."""

    hooks = Hooks("observer", {"start": _ise_start, "update": _ise_update})
    kind = "ise"

    def packed(self, ctx) -> np.ndarray:
        """[number of positions, their indices in X, a wrap flag per position]."""
        return np.array([len(ctx.position_indices), *ctx.positions()], dtype=np.float64)

    def initial(self, ctx) -> np.ndarray:
        """One integral per position, from 0."""
        return np.zeros(len(ctx.position_indices))

    def columns(self, acc, run) -> dict:
        """``ise_<state>`` per position (its unit squared times s); NaN for a diverged run."""
        names = [run.state_names[i] for i in run.position_indices]
        return {f"ise_{n}": NAN if run.diverged else float(a)
                for n, a in zip(names, acc, strict=True)}



# --- residual over the last window --------------------------------------------------------------
@hook
def _resid_start(acc, p, t, X, u, u_cmd, flag):
    for j in range(int(p[1])):
        acc[j] = 0.0


@hook
def _resid_update(acc, p, t, dt, X, u, u_cmd, flag):
    n = int(p[1])
    if t >= p[0]:  # p[0]: start of the window
        for j in range(n):
            v = abs(_position(X, p, 2, n, j))
            if v > acc[j]:
                acc[j] = v
    return False


@register_kind
@dataclass(frozen=True)
class Residual(ObserverBase):
    """max |position| over the last ``window`` seconds; NaN after a divergence or early stop."""

    window: float = 2.0  # s
    hooks = Hooks("observer", {"start": _resid_start, "update": _resid_update})
    kind = "residual"

    def __post_init__(self) -> None:
        check_real("", "residual_window", self.window, lo=0.0)

    def packed(self, ctx) -> np.ndarray:
        """[start of the window t_final - window (s), number of positions, their indices, a
        wrap flag per position]."""
        return np.array([ctx.t_final - self.window, len(ctx.position_indices),
                         *ctx.positions()], dtype=np.float64)

    def initial(self, ctx) -> np.ndarray:
        """One running max |q| per position, from 0."""
        return np.zeros(len(ctx.position_indices))

    def columns(self, acc, run) -> dict:
        """``residual_<state>`` per position; NaN for a run that diverged or stopped early."""
        names = [run.state_names[i] for i in run.position_indices]
        bad = run.diverged or run.stopped_early
        return {f"residual_{n}": NAN if bad else float(a) for n, a in zip(names, acc, strict=True)}



# --- fraction of time an element limits ---------------------------------------------------------
@hook
def _sat_start(acc, p, t, X, u, u_cmd, flag):
    acc[0] = 0.0
    acc[1] = flag


@hook
def _sat_update(acc, p, t, dt, X, u, u_cmd, flag):
    acc[0] += dt * acc[1]  # left Riemann: the flag holds over the step
    acc[1] = flag
    return False


@register_kind
@dataclass(frozen=True)
class SaturatedFraction(ObserverBase):
    """The fraction of [0, t_reached] during which an element (saturation) was limiting."""

    hooks = Hooks("observer", {"start": _sat_start, "update": _sat_update})
    kind = "saturated-fraction"

    def initial(self, ctx) -> np.ndarray:
        """[time (s) with an element limiting so far, the flag at the last step]."""
        return np.zeros(2)

    def columns(self, acc, run) -> dict:
        """``saturated_fraction``: that time over ``t_reached`` (0 when t_reached = 0)."""
        return {"saturated_fraction": float(acc[0]) / run.t_reached if run.t_reached > 0
                else 0.0}



def default_observers(*, settle_tol: float = 1e-3, settle_hold: float = 1.0,
                      residual_window: float = 2.0, stop_on_settle: bool = False) -> tuple:
    """The standard metrics of every run (the columns of ``underact run``)."""
    return (Settling(settle_tol, settle_hold, stop_on_settle), PeakAbsInput(), ControlEnergy(),
            ISE(), Residual(residual_window), SaturatedFraction())
