"""One entry point for closed-loop simulation: :func:`simulate`."""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np

from .._version import __version__
from ..controllers.finite_time import FiniteTimeController
from ..errors import ConfigError, NormalFormError
from ..plants.rotary_pendulum import RotaryPendulumParams
from . import kernels as K
from .result import RunMetrics, SimulationResult

__all__ = ["simulate", "Disturbance", "pack_controller"]


@dataclass(frozen=True, slots=True)
class Disturbance:
    """F_d(t) = amplitude * sin(omega * t) on the pendulum (N m), scenario 2 (SPEC.md section 6)."""

    amplitude: float = 0.0  # N m
    omega: float = 2.0  # rad/s

    def __post_init__(self) -> None:
        for f in ("amplitude", "omega"):
            v = getattr(self, f)
            if not math.isfinite(v):
                raise ConfigError(f"disturbance {f}: must be finite, got {v!r}")

    def __call__(self, t):
        return self.amplitude * np.sin(self.omega * np.asarray(t, dtype=float))


def pack_controller(controller: FiniteTimeController | None):
    """Arrays the compiled kernel reads: (kind, cp, scale, q, beta_pow, centers, inv_scale, inv_sigma2)."""
    cp = np.zeros(K.N_CP)
    if controller is None:
        return (K.CTRL_NONE, cp, np.ones(4), np.ones(5), np.zeros(4), np.zeros((0, 4)),
                np.ones(4), 1.0)
    law = controller.law
    d = controller.design
    cp[K.CP_SIGN] = law.phi_n_sign
    cp[K.CP_BETA_N] = law.beta[-1] * law.g_beta
    cp[K.CP_G_THETA] = law.g_theta
    cp[K.CP_TWO_S] = 2.0 * d.S
    cp[K.CP_LAW] = 0.0 if d.adaptive_law == "abs-2s" else 1.0
    cp[K.CP_LEAK] = d.leak
    cp[K.CP_GAMMA] = d.gamma
    cp[K.CP_THETA_MAX] = d.theta_hat_max
    cp[K.CP_A_NOM] = controller.nominal.a
    return (K.CTRL_FINITE_TIME, cp, law.scale.copy(), law.q.copy(), law.beta_pow.copy(),
            np.ascontiguousarray(law.centers), 1.0 / np.asarray(d.rbf.input_scale, float),
            1.0 / d.rbf.sigma**2)


def _check_positive(name: str, v: float) -> float:
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected a number, got {v!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise ConfigError(f"{name}: must be finite and > 0, got {v!r}")
    return v


def simulate(
    plant: RotaryPendulumParams,
    controller: FiniteTimeController | None,
    x0,
    *,
    t_final: float = 10.0,
    dt: float = 1e-4,
    disturbance: Disturbance | None = None,
    save_every: int = 10,
    settle_tol: float = 1e-3,
    settle_hold: float = 1.0,
    residual_window: float = 2.0,
    progress: bool = False,
    info: dict | None = None,
) -> SimulationResult:
    """Simulate the rotary pendulum ``plant`` under ``controller`` with fixed-step RK4.

    Parameters
    ----------
    plant : RotaryPendulumParams
        The *true* plant (the controller holds its own nominal parameters).
    controller : FiniteTimeController or None
        None simulates the unforced plant (u = 0).
    x0 : array (4,)
        Initial state [theta, theta_dot, phi, phi_dot].
    t_final, dt : float
        Horizon and step (s); ``t_final/dt`` is rounded to a whole number of steps.
    disturbance : Disturbance, optional
        Torque on the pendulum; none by default.
    save_every : int
        Keep one sample every this many steps (metrics use every step).
    settle_tol, settle_hold : float
        The run is *settled* when |theta| and |phi| stay below ``settle_tol`` (rad)
        from the settling time to the end, and that final stretch lasts at least
        ``settle_hold`` seconds.
    residual_window : float
        Residual max |theta|, |phi| are taken over the last this many seconds.
    progress : bool
        Show a progress bar on stderr.

    Returns
    -------
    SimulationResult
        Stops at divergence (|phi| reaching pi/2, a non-finite state, Theta_hat
        overflow) and reports its time and reason; no nan is stored.
    """
    if not isinstance(plant, RotaryPendulumParams):
        raise ConfigError(f"plant: expected RotaryPendulumParams, got {type(plant).__name__}")
    dt = _check_positive("dt", dt)
    t_final = _check_positive("t_final", t_final)
    if dt > 0.01:
        raise ConfigError(f"dt: must be <= 0.01 s for this stiff closed loop, got {dt!r}")
    n_steps = int(round(t_final / dt))
    if n_steps < 1:
        raise ConfigError(f"t_final: must be at least one step dt = {dt}, got {t_final!r}")
    if not isinstance(save_every, (int, np.integer)) or save_every < 1:
        raise ConfigError(f"save_every: must be an integer >= 1, got {save_every!r}")
    settle_tol = _check_positive("settle_tol", settle_tol)
    x0 = np.asarray(x0, dtype=np.float64)
    if x0.shape != (4,):
        raise ConfigError(f"x0: expected 4 values [theta, theta_dot, phi, phi_dot], got shape "
                          f"{x0.shape}")
    if not np.all(np.isfinite(x0)):
        raise ConfigError(f"x0: must be finite, got {x0.tolist()}")
    if controller is not None and not abs(x0[2]) < K.PHI_LIMIT:
        raise NormalFormError(f"x0: phi = {x0[2]:.6g} rad is outside |phi| < pi/2, where the "
                              f"normal form (eq. 7) and the controller are defined")
    dist = disturbance or Disturbance()
    kind, cp, scale, q, beta_pow, centers, inv_scale, inv_sigma2 = pack_controller(controller)
    n_w = 0 if controller is None else controller.n_states
    X = np.concatenate([x0, np.zeros(n_w) if controller is None else controller.initial_state()])
    n_save_max = n_steps // save_every + 3
    out_t = np.zeros(n_save_max)
    out_X = np.zeros((n_save_max, X.size))
    out_u = np.zeros(n_save_max)
    metrics = np.zeros(K.N_METRICS)
    metrics[K.M_LAST_EXCEED] = -1.0
    t_end_exact = n_steps * dt
    resid_start = t_end_exact - residual_window
    pp = plant.as_array()

    chunk = max(1, min(n_steps, int(round(0.5 / dt)))) if progress else n_steps
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_steps, unit="step", unit_scale=True, file=sys.stderr,
                   desc=(info or {}).get("label", "simulate"), leave=False)
    k = 0
    while k < n_steps:
        k_next = min(n_steps, k + chunk)
        K.run_segment(X, k, k_next, dt, int(save_every), pp, dist.amplitude, dist.omega, kind,
                      cp, scale, q, beta_pow, centers, inv_scale, inv_sigma2, settle_tol,
                      resid_start, out_t, out_X, out_u, metrics)
        if bar is not None:
            bar.update(k_next - k)
        k = k_next
        if metrics[K.M_STATUS] != K.STATUS_RUNNING:
            break
    if bar is not None:
        bar.close()

    status = int(metrics[K.M_STATUS])
    n_saved = int(metrics[K.M_N_SAVED])
    diverged = status != K.STATUS_RUNNING
    if not diverged and out_t[n_saved - 1] < t_end_exact - 0.5 * dt:
        out_t[n_saved] = t_end_exact
        out_X[n_saved] = X
        out_u[n_saved] = metrics[K.M_U_PREV]
        n_saved += 1
    t = out_t[:n_saved].copy()
    Xs = out_X[:n_saved].copy()
    u = out_u[:n_saved].copy()

    last_exceed = metrics[K.M_LAST_EXCEED]
    settling_time = 0.0 if last_exceed < 0 else last_exceed + dt
    settled = (not diverged) and (t_end_exact - settling_time >= settle_hold)
    theta_hat_final = Xs[-1, 4:]
    metrics_obj = RunMetrics(
        settled=bool(settled),
        settling_time_s=float(settling_time) if settled else None,
        peak_abs_u=float(metrics[K.M_PEAK_U]),
        control_energy=float(metrics[K.M_ENERGY]),
        final_theta_hat_norm=float(np.linalg.norm(theta_hat_final)) if n_w else None,
        diverged=bool(diverged),
        divergence_time_s=float(metrics[K.M_DIV_TIME]) if diverged else None,
        divergence_reason=K.STATUS_REASONS.get(status) if diverged else None,
        ise_theta=float(metrics[K.M_ISE_TH]),
        ise_phi=float(metrics[K.M_ISE_PH]),
        residual_theta=None if diverged else float(metrics[K.M_RESID_TH]),
        residual_phi=None if diverged else float(metrics[K.M_RESID_PH]),
        dt=dt,
        t_final=t_end_exact,
        t_reached=float(t[-1]),
    )
    cfg = {
        "version": __version__,
        "plant": plant.to_dict(),
        "controller": None if controller is None else {
            **controller.design.to_dict(), "nominal_plant": controller.nominal.to_dict()},
        "x0": x0.tolist(),
        "t_final": t_final,
        "dt": dt,
        "disturbance": {"amplitude": dist.amplitude, "omega": dist.omega},
        "save_every": int(save_every),
        "settle_tol": settle_tol,
        "settle_hold": settle_hold,
        "residual_window": residual_window,
    }
    if info:
        cfg.update({k: v for k, v in info.items() if k != "label"})
    nominal = controller.nominal if controller is not None else plant
    return SimulationResult(t=t, x=Xs[:, :4], theta_hat=Xs[:, 4:], u=u, metrics=metrics_obj,
                            config=cfg, nominal=nominal)
