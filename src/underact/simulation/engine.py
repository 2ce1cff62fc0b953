"""Batched closed-loop engine: B runs at once, compiled RK4, parallel over runs.

Every run may have its own plant parameters, initial state, disturbance and controller
design (same RBF centres). Metrics stream on every step, so a batch needs O(B) memory;
trajectories are kept only when asked for (``save_every``). The single-run
:func:`underact.simulate` is a batch of one through the same compiled code.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np

from ..controllers.baselines import Saturated
from ..controllers.finite_time import FiniteTimeController
from ..errors import ConfigError
from ..plants.rotary_pendulum import RotaryPendulumParams
from . import kernels as K
from .result import RunMetrics

__all__ = ["simulate_batch", "BatchResult", "random_plants", "pack_controllers", "execute"]


def _kernel_kind(c) -> int:
    if c is None:
        return K.CTRL_NONE
    return {"finite-time": K.CTRL_FINITE_TIME, "lqr": K.CTRL_LQR,
            "sliding-mode": K.CTRL_SLIDING}[c.kind]


def pack_controllers(controllers: list):
    """Per-run arrays the kernel reads, and the batch-wide RBF centres and grid levels.

    A :class:`Saturated` wrapper sets the run's u_max; the inner controller is packed.
    """
    B = len(controllers)
    u_max = np.zeros(B)
    inner = []
    for b, c in enumerate(controllers):
        if isinstance(c, Saturated):
            u_max[b] = c.u_max
            c = c.inner
        inner.append(c)
    kinds = {_kernel_kind(c) for c in inner}
    if len(kinds) != 1:
        raise ConfigError("controllers: every run of a batch must use the same kind of "
                          "controller")
    kind = kinds.pop()
    CP = np.zeros((B, K.N_CP))
    CP[:, K.CP_U_MAX] = u_max
    SCALE = np.ones((B, 4))
    Q = np.ones((B, 5))
    BETA_POW = np.zeros((B, 4))
    INV_SCALE = np.ones((B, 4))
    INV_SIGMA2 = np.ones(B)
    centers, levels = np.zeros((0, 4)), np.zeros(0)
    if kind == K.CTRL_FINITE_TIME:
        first = inner[0].design.rbf
        centers = np.ascontiguousarray(first.centers_array())
        levels = np.asarray(first.levels if first.is_grid else (), dtype=np.float64)
    for b, c in enumerate(inner):
        if kind == K.CTRL_LQR:
            CP[b, K.CP_K0:K.CP_K0 + 4] = c.K
        elif kind == K.CTRL_SLIDING:
            CP[b, K.CP_SIGN] = c.phi_n_sign
            CP[b, K.CP_G_THETA] = c.gain
            CP[b, K.CP_A_NOM] = c.nominal.a
            CP[b, K.CP_SM_C0:K.CP_SM_C0 + 3] = c.c
            CP[b, K.CP_SM_K] = c.design.k
            CP[b, K.CP_SM_ETA] = c.design.eta
            CP[b, K.CP_SM_PHI] = c.design.phi
            SCALE[b] = c.scale
        elif kind == K.CTRL_FINITE_TIME:
            d, law = c.design, c.law
            if d.rbf.centers != inner[0].design.rbf.centers or \
                    d.rbf.levels != inner[0].design.rbf.levels:
                raise ConfigError("controllers: every run of a batch must use the same RBF "
                                  "centres")
            CP[b, K.CP_SIGN] = law.phi_n_sign
            CP[b, K.CP_BETA_N] = law.beta[-1] * law.g_beta
            CP[b, K.CP_G_THETA] = law.g_theta
            CP[b, K.CP_TWO_S] = 2.0 * d.S
            CP[b, K.CP_LAW] = 0.0 if d.adaptive_law == "abs-2s" else 1.0
            CP[b, K.CP_LEAK] = d.leak
            CP[b, K.CP_GAMMA] = d.gamma
            CP[b, K.CP_THETA_MAX] = d.theta_hat_max
            CP[b, K.CP_A_NOM] = c.nominal.a
            SCALE[b] = law.scale
            Q[b] = law.q
            BETA_POW[b] = law.beta_pow
            INV_SCALE[b] = 1.0 / np.asarray(d.rbf.input_scale, float)
            INV_SIGMA2[b] = 1.0 / d.rbf.sigma**2
    return kind, CP, SCALE, Q, BETA_POW, centers, levels, INV_SCALE, INV_SIGMA2


def _positive(name: str, v) -> float:
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected a number, got {v!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise ConfigError(f"{name}: must be finite and > 0, got {v!r}")
    return v


@dataclass(frozen=True)
class _Raw:
    t: np.ndarray  # (B, S)
    X: np.ndarray  # (B, S, nx)
    u: np.ndarray  # (B, S)
    n_saved: np.ndarray  # (B,)
    metrics: np.ndarray  # (B, N_METRICS)
    X_final: np.ndarray  # (B, nx)
    n_steps: int
    dt: float


def execute(plants: list[RotaryPendulumParams], controllers: list, X0: np.ndarray, *,
            fd_amp, fd_omega, t_final: float, dt: float, save_every: int | None,
            settle_tol: float, residual_window: float, stop_hold: float,
            progress: bool = False, label: str = "simulate") -> _Raw:
    """Run the compiled batch kernel; shared by :func:`simulate` and :func:`simulate_batch`."""
    dt = _positive("dt", dt)
    t_final = _positive("t_final", t_final)
    if dt > 0.01:
        raise ConfigError(f"dt: must be <= 0.01 s for this stiff closed loop, got {dt!r}")
    n_steps = int(round(t_final / dt))
    if n_steps < 1:
        raise ConfigError(f"t_final: must be at least one step dt = {dt}, got {t_final!r}")
    if save_every is None:
        save_every = n_steps + 1  # keep only the first and last samples
    if not isinstance(save_every, (int, np.integer)) or save_every < 1:
        raise ConfigError(f"save_every: must be an integer >= 1 or None, got {save_every!r}")
    settle_tol = _positive("settle_tol", settle_tol)
    B = X0.shape[0]
    kind, CP, SCALE, Q, BETA_POW, centers, levels, INV_SCALE, INV_SIGMA2 = \
        pack_controllers(controllers)
    PP = np.stack([p.as_array() for p in plants])
    X = np.ascontiguousarray(X0, dtype=np.float64).copy()
    S = n_steps // save_every + 3
    out_t = np.zeros((B, S))
    out_X = np.zeros((B, S, X.shape[1]))
    out_u = np.zeros((B, S))
    M = np.zeros((B, K.N_METRICS))
    M[:, K.M_LAST_EXCEED] = -1.0
    resid_start = n_steps * dt - residual_window
    chunk = max(1, min(n_steps, int(round(0.5 / dt)))) if progress else n_steps
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_steps, unit="step", unit_scale=True, file=sys.stderr, desc=label,
                   leave=False)
    k = 0
    fd_amp = np.broadcast_to(np.asarray(fd_amp, float), (B,)).copy()
    fd_omega = np.broadcast_to(np.asarray(fd_omega, float), (B,)).copy()
    while k < n_steps:
        k_next = min(n_steps, k + chunk)
        K.run_batch(X, k, k_next, dt, int(save_every), PP, fd_amp, fd_omega, kind, CP, SCALE, Q,
                    BETA_POW, centers, levels, INV_SCALE, INV_SIGMA2, settle_tol, resid_start,
                    float(stop_hold), out_t, out_X, out_u, M)
        if bar is not None:
            bar.update(k_next - k)
        k = k_next
        if np.all(M[:, K.M_STATUS] != K.STATUS_RUNNING):
            break
    if bar is not None:
        bar.close()
    n_saved = M[:, K.M_N_SAVED].astype(np.int64)
    t_end = n_steps * dt
    for b in range(B):  # the final state is always the last sample
        if M[b, K.M_STATUS] == K.STATUS_RUNNING and out_t[b, n_saved[b] - 1] < t_end - 0.5 * dt:
            out_t[b, n_saved[b]] = t_end
            out_X[b, n_saved[b]] = X[b]
            out_u[b, n_saved[b]] = M[b, K.M_U_PREV]
            n_saved[b] += 1
    return _Raw(out_t, out_X, out_u, n_saved, M, X, n_steps, dt)


def run_metrics(row: np.ndarray, theta_final: np.ndarray | None, t_reached: float, *, dt: float,
                n_steps: int, settle_hold: float) -> RunMetrics:
    """RunMetrics of one run from the kernel's metrics row."""
    status = int(row[K.M_STATUS])
    diverged = status in (K.STATUS_PHI_LIMIT, K.STATUS_NONFINITE, K.STATUS_THETA_OVERFLOW)
    early = status == K.STATUS_SETTLED_STOP
    t_end = n_steps * dt
    last_exceed = row[K.M_LAST_EXCEED]
    settling_time = 0.0 if last_exceed < 0 else last_exceed + dt
    horizon = t_reached if early else t_end
    settled = (not diverged) and (horizon - settling_time >= settle_hold - 0.5 * dt)
    return RunMetrics(
        settled=bool(settled),
        settling_time_s=float(settling_time) if settled else None,
        peak_abs_u=float(row[K.M_PEAK_U]),
        control_energy=float(row[K.M_ENERGY]),
        final_theta_hat_norm=None if theta_final is None else float(np.linalg.norm(theta_final)),
        diverged=bool(diverged),
        divergence_time_s=float(row[K.M_DIV_TIME]) if diverged else None,
        divergence_reason=K.STATUS_REASONS.get(status) if diverged else None,
        ise_theta=float(row[K.M_ISE_TH]),
        ise_phi=float(row[K.M_ISE_PH]),
        residual_theta=None if (diverged or early) else float(row[K.M_RESID_TH]),
        residual_phi=None if (diverged or early) else float(row[K.M_RESID_PH]),
        dt=dt,
        t_final=t_end,
        t_reached=float(t_reached),
        saturated_fraction=float(row[K.M_SAT_TIME]) / t_reached if t_reached > 0 else 0.0,
    )


@dataclass(frozen=True)
class BatchResult:
    """Metrics of B runs as arrays (nan where a value does not apply), optional trajectories."""

    settled: np.ndarray  # (B,) bool
    settling_time_s: np.ndarray  # (B,) nan where not settled
    peak_abs_u: np.ndarray
    control_energy: np.ndarray
    final_theta_hat_norm: np.ndarray  # nan without controller
    diverged: np.ndarray  # (B,) bool
    divergence_time_s: np.ndarray  # nan where not diverged
    divergence_reason: list  # (B,) str or None
    ise_theta: np.ndarray
    ise_phi: np.ndarray
    residual_theta: np.ndarray  # nan after divergence or early exit
    residual_phi: np.ndarray
    t_reached: np.ndarray
    saturated_fraction: np.ndarray  # fraction of [0, t_reached] with |u| clipped at u_max
    dt: float
    t_final: float
    t: np.ndarray | None = None  # (B, S) saved times (valid up to n_saved)
    x: np.ndarray | None = None  # (B, S, 4)
    theta_hat: np.ndarray | None = None  # (B, S, M+1)
    u: np.ndarray | None = None  # (B, S)
    n_saved: np.ndarray | None = None  # (B,)

    def __len__(self) -> int:
        return len(self.settled)

    def run(self, i: int) -> RunMetrics:
        """Metrics of run i as a RunMetrics (None where a value does not apply)."""
        def opt(a):
            v = float(a[i])
            return None if math.isnan(v) else v

        return RunMetrics(
            settled=bool(self.settled[i]), settling_time_s=opt(self.settling_time_s),
            peak_abs_u=float(self.peak_abs_u[i]), control_energy=float(self.control_energy[i]),
            final_theta_hat_norm=opt(self.final_theta_hat_norm), diverged=bool(self.diverged[i]),
            divergence_time_s=opt(self.divergence_time_s),
            divergence_reason=self.divergence_reason[i], ise_theta=float(self.ise_theta[i]),
            ise_phi=float(self.ise_phi[i]), residual_theta=opt(self.residual_theta),
            residual_phi=opt(self.residual_phi), dt=self.dt, t_final=self.t_final,
            t_reached=float(self.t_reached[i]),
            saturated_fraction=float(self.saturated_fraction[i]))


def _nan(v):
    return np.nan if v is None else v


def simulate_batch(
    plants: RotaryPendulumParams | list[RotaryPendulumParams],
    controllers: FiniteTimeController | list | None,
    x0,
    *,
    t_final: float = 10.0,
    dt: float = 1e-4,
    disturbance_amplitude=0.0,
    disturbance_omega=2.0,
    save_every: int | None = None,
    stop_on_settle: bool = False,
    settle_tol: float = 1e-3,
    settle_hold: float = 1.0,
    residual_window: float = 2.0,
    progress: bool = False,
) -> BatchResult:
    """Simulate B closed loops at once (compiled, parallel over runs).

    Parameters
    ----------
    plants : params or list of B params
        The true plants (one for all, or one per run).
    controllers : controller, list of B controllers, or None
        Per-run designs must share the RBF centres. None: unforced plants.
    x0 : array (B, 4) or (4,)
        Initial states.
    disturbance_amplitude, disturbance_omega : float or array (B,)
        F_d = A sin(omega t) on the pendulum, per run.
    save_every : int or None
        Keep one sample every this many steps (None: first and last only, O(B) memory).
    stop_on_settle : bool
        Stop a run once it has stayed settled for ``settle_hold`` seconds (its residuals
        are then not measured).
    """
    x0 = np.asarray(x0, dtype=np.float64)
    if x0.ndim == 1:
        x0 = x0[None, :]
    if x0.ndim != 2 or x0.shape[1] != 4:
        raise ConfigError(f"x0: expected shape (B, 4), got {x0.shape}")
    B = x0.shape[0]
    if not np.all(np.isfinite(x0)):
        raise ConfigError("x0: must be finite")
    plist = [plants] * B if isinstance(plants, RotaryPendulumParams) else list(plants)
    if len(plist) != B or not all(isinstance(p, RotaryPendulumParams) for p in plist):
        raise ConfigError(f"plants: expected one RotaryPendulumParams or a list of {B}")
    clist = [controllers] * B if not isinstance(controllers, (list, tuple)) else list(controllers)
    if len(clist) != B:
        raise ConfigError(f"controllers: expected one controller or a list of {B}")
    closed = clist[0] is not None
    if closed and len({c.n_states for c in clist}) != 1:
        raise ConfigError("controllers: every run of a batch must have the same state size")
    if closed and np.any(np.abs(x0[:, 2]) >= K.PHI_LIMIT):
        raise ConfigError("x0: every phi must satisfy |phi| < pi/2, where the normal form "
                          "(eq. 7) and the controller are defined")
    for name, v in (("disturbance_amplitude", disturbance_amplitude),
                    ("disturbance_omega", disturbance_omega)):
        a = np.asarray(v, dtype=float)
        if a.shape not in ((), (B,)) or not np.all(np.isfinite(a)):
            raise ConfigError(f"{name}: expected a finite number or {B} finite numbers")
    n_w = clist[0].n_states if closed else 0
    X0 = np.concatenate([x0, np.zeros((B, n_w))], axis=1)
    raw = execute(plist, clist, X0, fd_amp=disturbance_amplitude, fd_omega=disturbance_omega,
                  t_final=t_final, dt=dt, save_every=save_every, settle_tol=settle_tol,
                  residual_window=residual_window,
                  stop_hold=settle_hold if stop_on_settle else 0.0, progress=progress,
                  label="batch")
    has_w = closed and n_w > 0
    runs = [run_metrics(raw.metrics[b], raw.X_final[b, 4:] if has_w else None,
                        raw.t[b, raw.n_saved[b] - 1], dt=raw.dt, n_steps=raw.n_steps,
                        settle_hold=settle_hold) for b in range(B)]
    keep = save_every is not None
    return BatchResult(
        settled=np.array([r.settled for r in runs]),
        settling_time_s=np.array([_nan(r.settling_time_s) for r in runs], float),
        peak_abs_u=np.array([r.peak_abs_u for r in runs]),
        control_energy=np.array([r.control_energy for r in runs]),
        final_theta_hat_norm=np.array([_nan(r.final_theta_hat_norm) for r in runs], float),
        diverged=np.array([r.diverged for r in runs]),
        divergence_time_s=np.array([_nan(r.divergence_time_s) for r in runs], float),
        divergence_reason=[r.divergence_reason for r in runs],
        ise_theta=np.array([r.ise_theta for r in runs]),
        ise_phi=np.array([r.ise_phi for r in runs]),
        residual_theta=np.array([_nan(r.residual_theta) for r in runs], float),
        residual_phi=np.array([_nan(r.residual_phi) for r in runs], float),
        t_reached=np.array([r.t_reached for r in runs]),
        saturated_fraction=np.array([r.saturated_fraction for r in runs]),
        dt=raw.dt, t_final=raw.n_steps * raw.dt,
        t=raw.t if keep else None, x=raw.X[:, :, :4] if keep else None,
        theta_hat=raw.X[:, :, 4:] if keep else None, u=raw.u if keep else None,
        n_saved=raw.n_saved if keep else None)


def random_plants(nominal: RotaryPendulumParams, n: int, *, spread: float = 0.2,
                  seed: int = 0, fields=("m", "l", "J", "L", "I")) -> list[RotaryPendulumParams]:
    """n plants with each field scaled by an independent factor uniform in [1-spread, 1+spread].

    Run i draws from its own stream ``SeedSequence(seed).spawn(n)[i]``, so a run's plant
    does not depend on the batch size (PARAMETERS.md: Monte Carlo default spread 0.2).
    """
    if not (0 <= spread < 1):
        raise ConfigError(f"spread: must lie in [0, 1), got {spread!r}")
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ConfigError(f"n: must be an integer >= 1, got {n!r}")
    out = []
    for child in np.random.SeedSequence(seed).spawn(int(n)):
        rng = np.random.default_rng(child)
        f = rng.uniform(1 - spread, 1 + spread, size=len(fields))
        out.append(nominal.perturbed(**dict(zip(fields, f.tolist(), strict=True))))
    return out
