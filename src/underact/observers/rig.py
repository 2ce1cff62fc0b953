"""What a rig's loop can meet: ``balanced`` (the pendulum held near upright at the end of the
run) and a track limit (the travel of a cart or an arm, a failure where it is reached).

==================  ==========================================================================
observer            columns
==================  ==========================================================================
Balanced            ``balanced``: the run reached its horizon without diverging or stopping
                    and the unactuated position stayed within ``tol`` of upright over the last
                    ``window`` seconds; ``balance_residual_<state>``: max |position| over that
                    window, for every position (NaN for a run that did not reach the horizon)
TrackLimit          ``track_limit_hit``, ``track_limit_time_s``: the first time |q_index|
                    exceeded ``limit``; the run stops there (a failure: it is not balanced)
==================  ==========================================================================

``settled`` (every position within 1e-3 for a second) is the ideal loop's success; on a rig
an encoder count alone is 3e-3 rad (QUBE-Servo 2), so a rig is judged by ``balanced``,
like ``underact hardware-check``: the final-state tolerance of the DFKI double-pendulum
benchmark's criteria (Wiebe et al., RealAIGym, 2023) for the same reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..parts import Hooks, check_real, hook
from ..registry import register_kind
from .standard import ObserverBase, Residual, _position, _resid_start, _resid_update

__all__ = ["Balanced", "TrackLimit", "BALANCE_TOL", "BALANCE_WINDOW", "EXIT_BAND", "EXIT_HOLD",
           "balance_residual_column"]

NAN = math.nan
BALANCE_TOL = 0.05  # rad, about 3 degrees
BALANCE_WINDOW = 1.0  # s
EXIT_BAND = 0.01  # rad: the rig's early exit, a fifth of the tolerance
EXIT_HOLD = 2.0  # s


@hook
def _bal_start(acc, p, t, X, u, u_cmd, flag):
    n = int(p[1])
    _resid_start(acc, p, t, X, u, u_cmd, flag)  # acc[:n], p[:2 + 2n]: the residual's layout
    for j in range(n):
        acc[n + 2 + j] = 0.0
    acc[n] = 0.0  # the last time the pendulum was outside the exit band: the start
    acc[n + 1] = 0.0  # 1 once the run exits early, balanced


@hook
def _bal_update(acc, p, t, dt, X, u, u_cmd, flag):
    n = int(p[1])
    band = p[2 + 2 * n]
    _resid_update(acc, p, t, dt, X, u, u_cmd, flag)  # the last window's max |q|
    if band > 0.0:
        if abs(_position(X, p, 2, n, n - 1)) >= band:  # outside the exit band: start again
            acc[n] = t
            for j in range(n):
                acc[n + 2 + j] = 0.0
        else:
            if t - acc[n] > p[3 + 2 * n] - p[4 + 2 * n] + 0.5 * dt:  # the hold's last window
                for j in range(n):
                    v = abs(_position(X, p, 2, n, j))
                    if v > acc[n + 2 + j]:
                        acc[n + 2 + j] = v
            if t - acc[n] >= p[3 + 2 * n] - 0.5 * dt:
                acc[n + 1] = 1.0  # held inside the band for the exit's hold: balanced
                return True
    return False


@register_kind
@dataclass(frozen=True)
class Balanced(Residual):
    """Held within ``tol`` of upright over the last ``window`` seconds (the last position
    coordinate is the unactuated one: the pendulum of every built-in plant). Its
    accumulators are the residual's (max |q| per position over the window), then the exit's.

    The rig's early exit (``exit_band`` > 0, a deviation from judging the last window, off by
    default): a run whose pendulum stays within ``exit_band`` (< ``tol``) of upright for
    ``exit_hold`` seconds stops there, balanced, and its residuals are the max |q| over the
    last ``window`` seconds of that hold (as over the last window of a whole run).
    ``underact montecarlo --loop rig`` uses it unless ``--no-early-exit``; on the studies of
    docs/hardware.md it changed no run's outcome (measured there)."""

    window: float = BALANCE_WINDOW  # s
    tol: float = BALANCE_TOL  # rad
    exit_band: float = 0.0  # rad; 0 = no early exit
    exit_hold: float = 2.0  # s
    hooks = Hooks("observer", {"start": _bal_start, "update": _bal_update})
    kind = "balanced"

    def __post_init__(self) -> None:
        check_real("", "balance_tol", self.tol, lo=0.0, lo_open=True)
        check_real("", "balance_window", self.window, lo=0.0, lo_open=True)
        check_real("", "balance_exit_band", self.exit_band, lo=0.0, hi=self.tol)
        if self.exit_band > 0.0:  # the exit's residual is over the hold's last window
            check_real("", "balance_exit_hold", self.exit_hold, lo=self.window)

    def packed(self, ctx) -> np.ndarray:
        """The residual's layout, then [exit band (rad), exit hold (s), window (s)]."""
        return np.concatenate([super().packed(ctx),
                               [self.exit_band, self.exit_hold, self.window]])

    def initial(self, ctx) -> np.ndarray:
        """The window's max |q| per position, the last time outside the exit band, the exit
        flag, and the max |q| per position over the hold's last window."""
        return np.zeros(2 * len(ctx.position_indices) + 2)

    def columns(self, acc, run) -> dict:
        """``balanced`` and ``balance_residual_<state>`` (see the module docstring), and
        ``balance_exit_s`` (the early exit's time; NaN: none)."""
        names = [run.state_names[i] for i in run.position_indices]
        n = len(names)
        exited = bool(acc[n + 1] != 0.0) and not run.diverged
        whole = exited or ((not run.diverged) and (not run.stopped_early)
                           and run.t_reached >= run.t_end - 0.5 * run.dt)
        res = acc[n + 2:] if exited else acc[:n]
        out = {f"balance_residual_{m}": float(a) if whole else NAN
               for m, a in zip(names, res, strict=True)}
        out["balanced"] = bool(whole and res[n - 1] < self.tol)
        out["balance_exit_s"] = float(run.t_reached) if exited else NAN
        return out


def balance_residual_column(columns) -> str | None:
    """Of ``columns`` (a table's or a run's metrics), the ``balance_residual_<state>`` of the
    unactuated position, the one :class:`Balanced` judges (the last position); None where
    the runs had no Balanced observer."""
    cols = [c for c in columns if str(c).startswith("balance_residual_")]
    return cols[-1] if cols else None


@hook
def _track_start(acc, p, t, X, u, u_cmd, flag):
    acc[0] = -1.0
    if abs(X[int(p[1])]) > p[0]:
        acc[0] = t


@hook
def _track_update(acc, p, t, dt, X, u, u_cmd, flag):
    if abs(X[int(p[1])]) > p[0]:  # p[0]: the limit, p[1]: the coordinate's index in X
        if acc[0] < 0.0:
            acc[0] = t
        return True
    return False


@register_kind
@dataclass(frozen=True)
class TrackLimit(ObserverBase):
    """The end of travel of coordinate ``index`` at ``+-limit`` (m or rad): the run stops the
    first time |q| exceeds it (e.g. the IP02 cart's track, +-0.3 m from its centre)."""

    limit: float
    index: int = 0
    hooks = Hooks("observer", {"start": _track_start, "update": _track_update})
    kind = "track-limit"

    def __post_init__(self) -> None:
        check_real("", "track_limit", self.limit, lo=0.0, lo_open=True)
        if isinstance(self.index, bool) or not isinstance(self.index, (int, np.integer)) \
                or self.index < 0:
            raise ConfigError(f"track_limit index: must be an integer >= 0, got {self.index!r}")

    def packed(self, ctx) -> np.ndarray:
        """[limit, index]."""
        return np.array([self.limit, float(self.index)])

    def initial(self, ctx) -> np.ndarray:
        """[first time past the limit], -1 while there is none."""
        return np.array([-1.0])

    def columns(self, acc, run) -> dict:
        """``track_limit_hit`` and ``track_limit_time_s`` (NaN if never)."""
        hit = bool(acc[0] >= 0.0)
        return {"track_limit_hit": hit, "track_limit_time_s": float(acc[0]) if hit else NAN}
