"""Compiled (numba) closed-loop kernels: plant (eq. 60-61) + normal form (eq. 7) + law (eq. 14, 51, 55).

The plant's accelerations and the normal coordinates are the *same source* as the
numpy reference (:func:`underact.plants.rotary_pendulum._accelerations`,
:func:`underact.normal_forms.rotary_pendulum._normal_coordinates`), compiled.
The controller law is a scalar-loop twin of
:class:`underact.controllers.finite_time.FiniteTimeLaw`; tests assert that both
agree to round-off.

Integration is classical fixed-step RK4 on the joint state ``X = [x, Theta_hat]``
(the adaptive weights are controller state, integrated with the plant). The
stage-1 derivative at X_{k+1} is reused as stage 1 of the next step. Metrics are
accumulated on every step (streaming), so a run needs O(1) memory beyond the
decimated trajectory it is asked to keep.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..normal_forms.rotary_pendulum import normal_coordinates_sc
from ..plants.rotary_pendulum import pendulum_accelerations_sc

# controller kinds
CTRL_NONE = 0
CTRL_FINITE_TIME = 1  # eq. (14), (51), (55); tau = 0 gives asymptotic backstepping
CTRL_LQR = 2  # u = -K x on the linearisation at upright
CTRL_SLIDING = 3  # sliding mode on the scaled normal form, boundary layer

# run status
STATUS_RUNNING = 0
STATUS_PHI_LIMIT = 1
STATUS_NONFINITE = 2
STATUS_THETA_OVERFLOW = 3
STATUS_SETTLED_STOP = 4  # early exit on settling (not a divergence)

STATUS_REASONS = {
    STATUS_PHI_LIMIT: "|phi| reached pi/2 (pendulum past horizontal; normal form undefined)",
    STATUS_NONFINITE: "non-finite state",
    STATUS_THETA_OVERFLOW: "Theta_hat overflow",
}

# controller scalars packed in cp
(CP_SIGN, CP_BETA_N, CP_G_THETA, CP_TWO_S, CP_LAW, CP_LEAK, CP_GAMMA, CP_THETA_MAX, CP_A_NOM,
 CP_U_MAX) = range(10)
CP_K0 = 10  # LQR gains K[0..3] at CP_K0..CP_K0+3
CP_SM_C0, CP_SM_C1, CP_SM_C2, CP_SM_K, CP_SM_ETA, CP_SM_PHI = range(10, 16)  # sliding mode
N_CP = 16

# metrics / carried state layout
(M_STATUS, M_DIV_TIME, M_PEAK_U, M_ENERGY, M_ISE_TH, M_ISE_PH, M_LAST_EXCEED,
 M_RESID_TH, M_RESID_PH, M_U_PREV, M_STEPS_DONE, M_N_SAVED, M_SAT_TIME, M_SAT_PREV) = range(14)
N_METRICS = 14

PHI_LIMIT = math.pi / 2
_FM = {"contract", "reassoc", "nsz", "arcp"}


@njit(cache=True, inline="always", fastmath=_FM)
def _spow(x, p):
    if x > 0.0:
        return x**p
    if x < 0.0:
        return -((-x) ** p)
    return 0.0


@njit(cache=True, inline="always", fastmath=_FM)
def _rbf_dot(X, n, s0, s1, s2, s3, centers, levels, inv_sigma2, feat, gbuf):
    """Fill feat with varpi_bar (eq. 13) and return Theta_hat^T varpi_bar.

    On a tensor grid of K levels the Gaussian factors per coordinate: 4K exponentials
    instead of K^4 (same values to a few ulp; node order = itertools.product).
    """
    m_nodes = centers.shape[0]
    nlev = levels.shape[0]
    if nlev > 0:
        for l in range(nlev):
            c = levels[l]
            d0 = s0 - c
            d1 = s1 - c
            d2 = s2 - c
            d3 = s3 - c
            gbuf[l] = math.exp(-d0 * d0 * inv_sigma2)
            gbuf[nlev + l] = math.exp(-d1 * d1 * inv_sigma2)
            gbuf[2 * nlev + l] = math.exp(-d2 * d2 * inv_sigma2)
            gbuf[3 * nlev + l] = math.exp(-d3 * d3 * inv_sigma2)
        off = 4 * nlev
        kk = nlev * nlev
        for i0 in range(nlev):
            for i1 in range(nlev):
                gbuf[off + i0 * nlev + i1] = gbuf[i0] * gbuf[nlev + i1]
                gbuf[off + kk + i0 * nlev + i1] = gbuf[2 * nlev + i0] * gbuf[3 * nlev + i1]
        for a in range(kk):
            pa = gbuf[off + a]
            base = a * kk
            for b in range(kk):
                feat[base + b] = pa * gbuf[off + kk + b]
    else:
        for i in range(m_nodes):
            d0 = s0 - centers[i, 0]
            d1 = s1 - centers[i, 1]
            d2 = s2 - centers[i, 2]
            d3 = s3 - centers[i, 3]
            feat[i] = math.exp(-(d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3) * inv_sigma2)
    feat[m_nodes] = 1.0
    th = 0.0
    for i in range(m_nodes + 1):
        th += X[n + i] * feat[i]
    return th


@njit(cache=True, fastmath=_FM)
def closed_loop_rhs(t, X, dX, pp, fd_amp, fd_omega, ctrl_kind, cp, scale, q, beta_pow,
                    centers, levels, inv_scale, inv_sigma2, feat, gbuf):
    """Write X' into dX; return (u applied, saturated?, status).

    status != 0 leaves dX undefined. Saturation (cp[CP_U_MAX] > 0) wraps every controller:
    the plant receives clip(u, -u_max, u_max); the controller's own state is unaffected.
    """
    u = 0.0
    ph = X[2]
    s = math.sin(ph)
    c = math.cos(ph)
    if ctrl_kind != CTRL_NONE and not (abs(ph) < PHI_LIMIT):
        # the normal form (eq. 7) needs |phi| < pi/2; for every controller the pendulum fell
        return np.nan, False, STATUS_PHI_LIMIT
    if ctrl_kind == CTRL_LQR:
        u = -(cp[CP_K0] * X[0] + cp[CP_K0 + 1] * X[1] + cp[CP_K0 + 2] * X[2]
              + cp[CP_K0 + 3] * X[3])
    elif ctrl_kind == CTRL_SLIDING:
        z1, z2, z3, z4 = normal_coordinates_sc(X[0], X[1], s, c, ph, X[3], cp[CP_A_NOM])
        w1 = z1 * scale[0]
        w2 = z2 * scale[1]
        w3 = z3 * scale[2]
        w4 = z4 * scale[3]
        sigma = cp[CP_SM_C0] * w1 + cp[CP_SM_C1] * w2 + cp[CP_SM_C2] * w3 + w4
        sat = sigma / cp[CP_SM_PHI]
        if sat > 1.0:
            sat = 1.0
        elif sat < -1.0:
            sat = -1.0
        v = (cp[CP_SM_C0] * w2 + cp[CP_SM_C1] * w3 + cp[CP_SM_C2] * w4 + cp[CP_SM_K] * sigma
             + cp[CP_SM_ETA] * sat)
        u = -cp[CP_SIGN] * cp[CP_G_THETA] * v
    elif ctrl_kind == CTRL_FINITE_TIME:
        n = 4
        z1, z2, z3, z4 = normal_coordinates_sc(X[0], X[1], s, c, ph, X[3], cp[CP_A_NOM])
        # errors of eq. (14) on the scaled chain w = scale * z
        e = z1 * scale[0]
        e = _spow(z2 * scale[1], 1.0 / q[1]) + beta_pow[1] * e
        e = _spow(z3 * scale[2], 1.0 / q[2]) + beta_pow[2] * e
        e = _spow(z4 * scale[3], 1.0 / q[3]) + beta_pow[3] * e
        th = _rbf_dot(X, n, z1 * inv_scale[0], z2 * inv_scale[1], z3 * inv_scale[2],
                      z4 * inv_scale[3], centers, levels, inv_sigma2, feat, gbuf)
        # spow(e_n, q_{n+1}) and |e_n|^{2S} share one logarithm
        ae = abs(e)
        if ae > 0.0:
            log_e = math.log(ae)
            v = math.exp(q[n] * log_e)
            if e < 0.0:
                v = -v
            if cp[CP_LAW] == 0.0:  # eq. (55) as |e_n|^{2S} (default, SPEC.md section 5)
                drive = math.exp(cp[CP_TWO_S] * log_e)
            else:  # the literal reading e_n^{q_{n+1}}
                drive = v
        else:
            v = 0.0
            drive = 0.0
        # control, eq. (51)
        u = -cp[CP_SIGN] * (cp[CP_BETA_N] + th * cp[CP_G_THETA]) * v
        g = cp[CP_GAMMA]
        leak = cp[CP_LEAK]
        m1 = centers.shape[0] + 1
        if leak == 0.0:
            gd = g * drive
            for i in range(m1):
                dX[n + i] = gd * feat[i]
        else:
            for i in range(m1):
                dX[n + i] = g * (feat[i] * drive - leak * X[n + i])
    saturated = False
    u_max = cp[CP_U_MAX]
    if u_max > 0.0:
        if u > u_max:
            u = u_max
            saturated = True
        elif u < -u_max:
            u = -u_max
            saturated = True
    fd = fd_amp * math.sin(fd_omega * t) if fd_amp != 0.0 else 0.0
    thdd, phdd = pendulum_accelerations_sc(X[1], s, c, X[3], u, fd, pp[0], pp[1], pp[2], pp[3],
                                           pp[4], pp[5], pp[6], pp[7], pp[8])
    dX[0] = X[1]
    dX[1] = thdd
    dX[2] = X[3]
    dX[3] = phdd
    return u, saturated, STATUS_RUNNING


@njit(cache=True, fastmath=_FM)
def run_segment(X, k_start, k_end, dt, save_every, pp, fd_amp, fd_omega, ctrl_kind, cp, scale,
                q, beta_pow, centers, levels, inv_scale, inv_sigma2, settle_tol, resid_start,
                stop_hold, out_t, out_X, out_u, metrics):
    """Advance X (in place) from step k_start to k_end; stream metrics; save every save_every.

    ``metrics`` carries the running state between segments (layout M_*). On divergence
    the status is set, X keeps the last good state and the loop stops.
    """
    nx = X.shape[0]
    feat = np.empty(centers.shape[0] + 1)
    nlev = levels.shape[0]
    gbuf = np.empty(4 * nlev + 2 * nlev * nlev)
    k1 = np.empty(nx)
    k2 = np.empty(nx)
    k3 = np.empty(nx)
    k4 = np.empty(nx)
    tmp = np.empty(nx)
    n_saved = int(metrics[M_N_SAVED])
    if k_start == 0:
        u, sat0, st = closed_loop_rhs(0.0, X, k1, pp, fd_amp, fd_omega, ctrl_kind, cp, scale, q,
                                beta_pow, centers, levels, inv_scale, inv_sigma2, feat, gbuf)
        if st != STATUS_RUNNING:
            metrics[M_STATUS] = st
            metrics[M_DIV_TIME] = 0.0
            return
        metrics[M_U_PREV] = u
        metrics[M_SAT_PREV] = 1.0 if sat0 else 0.0
        metrics[M_PEAK_U] = abs(u)
        if max(abs(X[0]), abs(X[2])) >= settle_tol:
            metrics[M_LAST_EXCEED] = 0.0
        out_t[0] = 0.0
        out_X[0, :] = X
        out_u[0] = u
        n_saved = 1
    else:
        u, sat0, st = closed_loop_rhs(k_start * dt, X, k1, pp, fd_amp, fd_omega, ctrl_kind, cp, scale,
                                q, beta_pow, centers, levels, inv_scale, inv_sigma2, feat, gbuf)
    half = 0.5 * dt
    for k in range(k_start, k_end):
        t = k * dt
        for j in range(nx):
            tmp[j] = X[j] + half * k1[j]
        _, _, st = closed_loop_rhs(t + half, tmp, k2, pp, fd_amp, fd_omega, ctrl_kind, cp, scale,
                                q, beta_pow, centers, levels, inv_scale, inv_sigma2, feat, gbuf)
        if st == STATUS_RUNNING:
            for j in range(nx):
                tmp[j] = X[j] + half * k2[j]
            _, _, st = closed_loop_rhs(t + half, tmp, k3, pp, fd_amp, fd_omega, ctrl_kind, cp,
                                    scale, q, beta_pow, centers, levels, inv_scale, inv_sigma2, feat, gbuf)
        if st == STATUS_RUNNING:
            for j in range(nx):
                tmp[j] = X[j] + dt * k3[j]
            _, _, st = closed_loop_rhs(t + dt, tmp, k4, pp, fd_amp, fd_omega, ctrl_kind, cp,
                                    scale, q, beta_pow, centers, levels, inv_scale, inv_sigma2, feat, gbuf)
        t_new = (k + 1) * dt
        if st == STATUS_RUNNING:
            sixth = dt / 6.0
            for j in range(nx):
                tmp[j] = X[j] + sixth * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            th2 = 0.0  # |Theta_hat|^2; inf or nan in any weight propagates into it
            for j in range(4, nx):
                th2 += tmp[j] * tmp[j]
            if not (math.isfinite(tmp[0]) and math.isfinite(tmp[1]) and math.isfinite(tmp[2])
                    and math.isfinite(tmp[3]) and math.isfinite(th2)):
                st = STATUS_NONFINITE
            elif math.sqrt(th2) > cp[CP_THETA_MAX]:
                st = STATUS_THETA_OVERFLOW
        if st == STATUS_RUNNING:
            u_new, sat_new, st = closed_loop_rhs(t_new, tmp, k1, pp, fd_amp, fd_omega, ctrl_kind, cp,
                                        scale, q, beta_pow, centers, levels, inv_scale,
                                        inv_sigma2, feat, gbuf)
            if st == STATUS_RUNNING and not math.isfinite(u_new):
                st = STATUS_NONFINITE
        if st != STATUS_RUNNING:
            metrics[M_STATUS] = st
            metrics[M_DIV_TIME] = t_new
            metrics[M_STEPS_DONE] = k
            # keep the last good state as the final sample
            if n_saved == 0 or out_t[n_saved - 1] != t:
                out_t[n_saved] = t
                out_X[n_saved, :] = X
                out_u[n_saved] = metrics[M_U_PREV]
                n_saved += 1
            metrics[M_N_SAVED] = n_saved
            return
        for j in range(nx):
            X[j] = tmp[j]
        u_prev = metrics[M_U_PREV]
        metrics[M_ENERGY] += half * (u_prev * u_prev + u_new * u_new)  # trapezoid, int u^2 dt
        metrics[M_SAT_TIME] += dt * metrics[M_SAT_PREV]  # left Riemann: held over the step
        metrics[M_SAT_PREV] = 1.0 if sat_new else 0.0
        au = abs(u_new)
        if au > metrics[M_PEAK_U]:
            metrics[M_PEAK_U] = au
        metrics[M_U_PREV] = u_new
        ath = abs(X[0])
        aph = abs(X[2])
        metrics[M_ISE_TH] += dt * X[0] * X[0]
        metrics[M_ISE_PH] += dt * X[2] * X[2]
        if max(ath, aph) >= settle_tol:
            metrics[M_LAST_EXCEED] = t_new
        if t_new >= resid_start:
            if ath > metrics[M_RESID_TH]:
                metrics[M_RESID_TH] = ath
            if aph > metrics[M_RESID_PH]:
                metrics[M_RESID_PH] = aph
        stop = False
        if stop_hold > 0.0:
            settled_from = metrics[M_LAST_EXCEED] + dt if metrics[M_LAST_EXCEED] >= 0.0 else 0.0
            stop = t_new - settled_from >= stop_hold - 0.5 * dt
        if (k + 1) % save_every == 0 or stop:
            out_t[n_saved] = t_new
            out_X[n_saved, :] = X
            out_u[n_saved] = u_new
            n_saved += 1
        if stop:
            metrics[M_STATUS] = STATUS_SETTLED_STOP
            metrics[M_STEPS_DONE] = k + 1
            metrics[M_N_SAVED] = n_saved
            return
    metrics[M_STEPS_DONE] = k_end
    metrics[M_N_SAVED] = n_saved


@njit(cache=True, parallel=True, fastmath=_FM)
def run_batch(X, k_start, k_end, dt, save_every, PP, FD_AMP, FD_OMEGA, ctrl_kind, CP, SCALE, Q,
              BETA_POW, centers, levels, INV_SCALE, INV_SIGMA2, settle_tol, resid_start,
              stop_hold, OUT_T, OUT_X, OUT_U, METRICS):
    """run_segment for every run of a batch (leading axis B), in parallel over runs.

    Runs that stopped (divergence or early settling) are skipped; each run's arithmetic is
    exactly that of a single run, so a batch equals a loop of single runs bit for bit.
    """
    for b in prange(X.shape[0]):
        if METRICS[b, M_STATUS] == STATUS_RUNNING:
            run_segment(X[b], k_start, k_end, dt, save_every, PP[b], FD_AMP[b], FD_OMEGA[b],
                        ctrl_kind, CP[b], SCALE[b], Q[b], BETA_POW[b], centers, levels,
                        INV_SCALE[b], INV_SIGMA2[b], settle_tol, resid_start, stop_hold,
                        OUT_T[b], OUT_X[b], OUT_U[b], METRICS[b])
