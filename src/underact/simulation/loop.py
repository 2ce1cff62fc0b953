"""The run loop, written once: classical fixed-step RK4 of one run over the hooks.

:func:`run_one` (with its helpers :func:`save` and :func:`finish`) is plain Python. It is
the only source of the loop: the kernel factory (:mod:`underact.simulation.kernel`) pastes
its text into each generated kernel module, where numba compiles it as it stands (the
scalar path), and hands the same function to the vectorizer
(:mod:`underact.simulation.vectorize`), which rewrites it to run W runs in SIMD lanes (the
lane path), as it does the parts' hooks. The Gymnasium environments (:mod:`underact.envs`)
run it too. A change to how a run integrates, saves or stops is made here and reaches
every one of them.

The loop calls four functions that the factory generates per combination of parts, into
the same module: they make the parts' views of the tables and call the parts' hooks.

=================================================  ==========================================
``rhs(k, t, X, dX, LAY, sample, P, D, S)``         the joint derivative X' into dX, the
                                                   elements sampled first where ``sample``;
                                                   returns ``(u_cmd, u, flag, status)``
``ctrl_check(X, P, LAY)``                          the controller's ``check`` of its state
                                                   (0 without a controller)
``observe_start(ACC, P, LAY, X, u, u_cmd, flag)``  every observer's ``start`` at t = 0
``observe_update(ACC, P, LAY, t, dt, X, u,``       every observer's ``update`` after an
``u_cmd, flag)``                                   accepted step; True: the run stops
=================================================  ==========================================

The joint state is ``X = [x (plant), w (controller), c (elements)]``. The stage-1
derivative at X_{k+1} is reused as stage 1 of the next step; the elements' discrete states
are updated (``sample``) in exactly that evaluation, at the step boundaries. A run's rows of
the output tables (``out_t``, ``out_X``, ``out_u``) and its ``meta`` row (the ``META_*``
entries) are its own: on the lane path they are per-run rows of the block's runs.

A run ends with one of the status codes of :mod:`underact.parts`: a failed step (a hook's
status, a state or input not finite) keeps the last good state as the last sample; an
observer's stop saves the state it stopped at.
"""

from __future__ import annotations

from ..parts import STATUS_NONFINITE, STATUS_RUNNING, STATUS_STOPPED

__all__ = ["run_one", "save", "finish", "LOOP_FUNCTIONS", "WORK", "META_STATUS", "META_DIV_TIME",
           "META_STEPS", "META_N_SAVED", "META_U_PREV", "N_META"]

# a run's meta row: its status, the time of its failure, the steps it made, the samples it
# saved and the input of its last accepted step
META_STATUS, META_DIV_TIME, META_STEPS, META_N_SAVED, META_U_PREV = range(5)
N_META = 5

# what each kernel module defines for its combination (the table above) and the loop calls;
# in this module, where the loop is only text, they are None
rhs = ctrl_check = observe_start = observe_update = is_finite = None

# the vectorizer lists hooks it rewrote; the loop and the generated functions are not hooks
__kernel_machinery__ = True

# the functions of this module a kernel module holds (their text), callees first
LOOP_FUNCTIONS = ("save", "finish", "run_one")
# run_one's work arrays: the lane version stores into them in every lane outside a varying
# branch (a lane whose run has ended never reads them again)
WORK = ("S", "k1", "k2", "k3", "k4", "tmp")


def save(out_t, out_X, out_u, n, t, X, u):
    """Sample n of a run: its time, state and input."""
    out_t[n] = t
    for j in range(X.shape[0]):
        out_X[n, j] = X[j]
    out_u[n] = u


def finish(meta, steps, n_saved, u_prev):
    """A run's meta row where it ends or pauses: the steps made, the samples saved and the
    input of the last accepted step (its status is written where it is decided)."""
    meta[META_STEPS] = steps
    meta[META_N_SAVED] = n_saved
    meta[META_U_PREV] = u_prev


def run_one(  # noqa: C901, PLR0912 (the RK4 step kept whole: its machine code, and the bits)
        X, D, ACC, P, LAY, k_start, k_end, dt, save_every, out_t, out_X, out_u, meta, S,
        k1, k2, k3, k4, tmp):
    """One run from step k_start to k_end (a run whose status is set is left alone). No
    allocation here: the work arrays (S, k1 .. k4, tmp: :data:`WORK`) come from the caller;
    nothing reads what a run that has ended left in them."""
    if meta[META_STATUS] != STATUS_RUNNING:
        return
    nX = X.shape[0]
    n_saved = int(meta[META_N_SAVED])
    if k_start == 0:  # (a run starts with nothing saved: n_saved is 0)
        u_cmd, u, flag, st = rhs(0, 0.0, X, k1, LAY, True, P, D, S)
        if st == 0 and not is_finite(u):
            st = STATUS_NONFINITE
        u_prev = u if st == 0 else 0.0
        save(out_t, out_X, out_u, n_saved, 0.0, X, u_prev)
        n_saved += 1
        if st != 0:  # the initial state fails: the run is its one sample
            meta[META_STATUS] = st
            finish(meta, 0, n_saved, u_prev)
            return
        observe_start(ACC, P, LAY, X, u, u_cmd, flag)
    else:  # a later chunk: stage 1 again at the step it starts from (no sampling)
        u_cmd, u, flag, st = rhs(k_start, k_start * dt, X, k1, LAY, False, P, D, S)
        u_prev = meta[META_U_PREV]
    half = 0.5 * dt
    sixth = dt / 6.0
    for k in range(k_start, k_end):
        t = k * dt
        # the stages: after a failed one the rest evaluate nothing (their sums are not used)
        for j in range(nX):
            tmp[j] = X[j] + half * k1[j]
        st = rhs(k, t + half, tmp, k2, LAY, False, P, D, S)[3]
        for j in range(nX):
            tmp[j] = X[j] + half * k2[j]
        if st == 0:
            st = rhs(k, t + half, tmp, k3, LAY, False, P, D, S)[3]
        for j in range(nX):
            tmp[j] = X[j] + dt * k3[j]
        if st == 0:
            st = rhs(k, t + dt, tmp, k4, LAY, False, P, D, S)[3]
        t_new = (k + 1) * dt
        bad = False
        for j in range(nX):  # the combine and the finiteness check in one pass
            v = X[j] + sixth * ((k1[j] + 2.0 * k2[j]) + (2.0 * k3[j] + k4[j]))
            tmp[j] = v
            bad = bad or not is_finite(v)
        if st == 0 and bad:
            st = STATUS_NONFINITE
        if st == 0:
            st = ctrl_check(tmp, P, LAY)
        if st == 0:  # stage 1 of the next step, where the elements sample
            u_cmd, u, flag, st = rhs(k + 1, t_new, tmp, k1, LAY, True, P, D, S)
            if st == 0 and not is_finite(u):
                st = STATUS_NONFINITE
        if st != 0:  # the step failed: X stays the last good state, and its last sample
            meta[META_STATUS] = st
            meta[META_DIV_TIME] = t_new
            if n_saved == 0 or out_t[n_saved - 1] != t:
                save(out_t, out_X, out_u, n_saved, t, X, u_prev)
                n_saved += 1
            finish(meta, k, n_saved, u_prev)
            return
        for j in range(nX):
            X[j] = tmp[j]
        stop = observe_update(ACC, P, LAY, t_new, dt, X, u, u_cmd, flag)
        u_prev = u
        if (k + 1) % save_every == 0 or stop:
            save(out_t, out_X, out_u, n_saved, t_new, X, u)
            n_saved += 1
        if stop:
            meta[META_STATUS] = STATUS_STOPPED
            finish(meta, k + 1, n_saved, u_prev)
            return
    finish(meta, k_end, n_saved, u_prev)
