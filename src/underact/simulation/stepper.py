"""The engine's run loop stepped from outside: plants under an input set between calls.

:class:`ExternalStepper` is the kernel of a plant whose input is an
:class:`~underact.elements.external_input.ExternalInput` (then the elements given, e.g. the
DC motor), with no controller and no disturbance, run by the engine's own loop
(:func:`underact.simulation.loop.run_one`) for a number of steps at a time, each row from its
own step. The Gymnasium environments (:mod:`underact.envs`) and the software-in-the-loop
runs of an exported controller (:mod:`underact.export.sil`) step their plants with it.

It runs on the engine's paths, chosen as :func:`underact.simulate` chooses them
(:func:`~underact.simulation.simulate.engine_width`): the scalar ``run_one`` per row, or
the lane kernel (the same loop rewritten for SIMD lanes) over blocks of rows gathered from
the tables and scattered back. The lane kernel steps all the runs of a block over the same
step numbers, while each row has its own; so the lanes are taken only where no stepped part
reads the step or the time (:func:`reads_time`), the plant's and elements' hooks of the
library among them; then a row's path through the loop depends on its step only through
``k_start == 0`` (a run's first step), and the rows are blocked by that. The step counts,
failure times and saved times in the tables are each row's own, on either path.
"""

from __future__ import annotations

import dis
import inspect

import numpy as np

from ..errors import ConfigError
from ..parts import CONTRACT, FASTMATH

__all__ = ["ExternalStepper", "reads_time"]

_DRIVERS: dict = {}
_NEVER = 2**62  # a save period no run reaches: a stepped row keeps no trajectory


class ExternalStepper:
    """The engine's loop for n rows (environments, or the plants of software-in-the-loop
    runs): the kernel of the plant with the input as an
    :class:`~underact.elements.external_input.ExternalInput` (then ``elements``, e.g. the
    motor), no controller and no disturbance; its tables, one row each; and a driver that
    runs each row from its own step (its own time).

    ``lanes``: the engine path, as :func:`underact.simulate` takes it (None: automatic, the
    lanes for n of at least one vector; 1: scalar; 4 or 8 runs per vector). ``width`` is the
    path taken: 1 also where a part reads the time (:func:`reads_time`)."""

    def __init__(self, plant, elements: list, n: int, dt: float, lanes: int | None = None):
        from ..disturbances.sine import SineDisturbance
        from ..elements.external_input import ExternalInput
        from . import kernel as K
        from .simulate import engine_width

        els = [ExternalInput(), *elements]
        none = SineDisturbance()  # amplitude 0: no force (its hook returns 0 before reading t)
        spec = K.KernelSpec(plant=type(plant).hooks, disturbance=type(none).hooks,
                            normal_form=None, controller=None,
                            elements=tuple(type(e).hooks for e in els))
        self.kernel = K.build_kernel(spec)
        nx = plant.n_states
        blocks = K.Blocks(x=np.zeros((n, nx)), p_plant=np.tile(plant.packed(), (n, 1)),
                          p_dist=np.tile(none.packed(), (n, 1)),
                          c=[np.zeros((n, e.n_continuous)) for e in els],
                          p_elem=[np.tile(e.packed(dt=dt), (n, 1)) for e in els],
                          d_elem=[np.tile(e.initial_discrete(), (n, 1)) for e in els],
                          p_obs=[], acc=[])
        self.LAY, self.X, self.P, self.D, self.ACC = self.kernel.slots.fill(blocks)
        if self.X.shape[1] != nx:
            raise ValueError("a stepped loop has no state beside the plant's")
        self.n_p = int(self.LAY[self.kernel.slots.p_plant])  # the plant's columns of P
        self.dt = dt
        self.out_t, self.out_u = np.zeros((n, 2)), np.zeros((n, 2))
        self.out_X = np.zeros((n, 2, nx))
        self.META = np.zeros((n, K.N_META))
        width = engine_width(lanes, n)
        timed = [h for h in (type(plant).hooks, *(type(e).hooks for e in els)) if reads_time(h)]
        if width > 1 and timed:
            if lanes is not None:
                raise ConfigError(f"lanes: {lanes} runs per vector cannot step this plant: its "
                                  f"{timed[0].kind} reads the step or the time, and a block's "
                                  f"rows step from their own; choose None or 1 (scalar)")
            width = 1
        self.width = width
        self.scalar_reruns = 0  # blocks the lane stepper ran on the scalar path (a loop bound)
        if width == 1:
            self.run = _driver(self.kernel)
        else:
            lk = K.build_lane_kernel(spec, width)
            self.block = lk.width  # rows per block: BLOCK_VECTORS vectors of width rows
            self.run = _lane_driver(self.kernel, lk)

    def reset(self, i: int, x0, p_plant) -> None:
        """Row i from state x0 on a plant of packed parameters p_plant, input 0."""
        self.X[i] = x0
        self.P[i, :self.n_p] = p_plant
        self.D[i, 0] = 0.0
        self.META[i] = 0.0

    def step(self, idx, actions, k0, n: int) -> None:
        """Rows idx, each from its step k0 for n steps, under their inputs ``actions``."""
        idx, k0 = np.asarray(idx, np.int64), np.asarray(k0, np.int64)
        self.D[idx, 0] = actions
        if self.width == 1:
            self.run(self.X, self.D, self.ACC, self.P, self.LAY, k0, n, self.dt, self.out_t,
                     self.out_X, self.out_u, self.META, idx)
            return
        rows, k_rows, k_block = _blocks(idx, k0, self.block)
        self.scalar_reruns += self.run(self.X, self.D, self.ACC, self.P, self.LAY, rows, k_rows,
                                       k_block, n, self.dt, self.out_t, self.out_X, self.out_u,
                                       self.META)


def reads_time(hooks) -> bool:
    """Whether any of a part's hooks (a :class:`~underact.parts.Hooks`) reads its step ``k``
    or time ``t`` argument: their Python code loads it (to compute with it or to pass it on).
    A part that does not gives the same results at every step number, which the lane
    stepper relies on."""
    for spec in CONTRACT[hooks.kind]:
        at = [i for i, a in enumerate(spec.args) if a in ("k", "t")]
        if not at:
            continue
        py = hooks.functions[spec.name].py_func
        params = list(inspect.signature(py).parameters)
        names = {params[i] for i in at}
        for ins in dis.get_instructions(py):
            vals = ins.argval if isinstance(ins.argval, tuple) else (ins.argval,)
            if (ins.opname.startswith(("LOAD_FAST", "LOAD_DEREF", "LOAD_CLOSURE"))
                    and names.intersection(vals)):
                return True
    return False


def _blocks(idx, k0, W: int):
    """The lane stepper's blocks of W rows: the rows at their first step (k0 = 0, which runs
    the loop's start) in blocks of their own, the others after them; each block's rows
    (-1: an idle lane, only at a block's end), each row's own step, and the step its block
    runs from (0, or 1 for rows past their first step)."""
    first = k0 == 0
    n0 = int(np.count_nonzero(first))
    n1 = idx.size - n0
    b0, b1 = -(-n0 // W), -(-n1 // W)
    rows, k_rows = np.full((b0 + b1) * W, -1, np.int64), np.zeros((b0 + b1) * W, np.int64)
    if n0 and n1:
        rows[:n0], rows[b0 * W:b0 * W + n1] = idx[first], idx[~first]
        k_rows[b0 * W:b0 * W + n1] = k0[~first]
    else:  # one kind of row (the usual step): no selection
        rows[:idx.size], k_rows[:idx.size] = idx, k0
    k_block = np.zeros(b0 + b1, np.int64)
    k_block[b0:] = 1
    return rows.reshape(-1, W), k_rows.reshape(-1, W), k_block


def _driver(kernel):
    """run_one of a kernel for each of the rows idx, from its own step K0[b], on numba's
    threads (compiled once per process and kernel)."""
    if kernel.key in _DRIVERS:
        return _DRIVERS[kernel.key]
    import numba

    run_one, n_view = kernel.namespace["run_one"], int(kernel.slots.n_view)

    @numba.njit(nogil=True, fastmath=FASTMATH, parallel=True)
    def run_each(X, D, ACC, P, LAY, K0, n, dt, OUT_T, OUT_X, OUT_U, META, idx):
        nX = X.shape[1]
        for j in numba.prange(idx.shape[0]):
            b = idx[j]
            S = np.empty(max(1, LAY[n_view]))
            work = np.empty((5, nX))
            run_one(X[b], D[b], ACC[b], P[b], LAY, K0[j], K0[j] + n, dt, _NEVER, OUT_T[b],
                    OUT_X[b], OUT_U[b], META[b], S, work[0], work[1], work[2], work[3],
                    work[4])

    _DRIVERS[kernel.key] = run_each
    return run_each


def _lane_driver(kernel, lk):
    """The lane kernel over blocks of rows (:func:`_blocks`), on numba's threads: each
    block's rows gathered into lane tables, run from the block's step, and scattered back
    with each row's step count, failure time and saved time shifted to its own step; a
    block whose rows differ in a loop bound (the lane kernel flags it) is dropped and run
    again on the scalar path from the tables, which it left alone. Returns the number of
    such blocks (compiled once per process and kernel)."""
    key = (kernel.key, lk.key)
    if key in _DRIVERS:
        return _DRIVERS[key]
    import numba

    from .loop import META_STATUS, N_META

    run_one, n_view = kernel.namespace["run_one"], int(kernel.slots.n_view)
    run_lanes, W = lk.run_lanes, lk.width
    gather, scatter, own_step = _lane_helpers()

    @numba.njit(nogil=True, fastmath=FASTMATH, parallel=True)
    def run_lane_blocks(X, D, ACC, P, LAY, ROWS, K_ROW, K_BLOCK, n, dt, OUT_T, OUT_X, OUT_U,
                        META):
        nX, nS = X.shape[1], OUT_T.shape[1]
        reruns = 0
        for blk in numba.prange(ROWS.shape[0]):
            XL, DL = np.empty((1, nX, W)), np.empty((1, D.shape[1], W))
            AL, PL = np.empty((1, ACC.shape[1], W)), np.empty((1, P.shape[1], W))
            OT, OX, OU = np.empty((W, nS)), np.empty((W, nS, nX)), np.empty((W, nS))
            MT, NU = np.empty((W, N_META)), np.zeros((1, 1))
            nb = 0
            for lane in range(W):
                b = ROWS[blk, lane]
                if b >= 0:
                    nb += 1
                else:  # an idle lane: a copy of the block's first row, never active
                    b = ROWS[blk, 0]
                gather(X, XL, b, lane)
                gather(D, DL, b, lane)
                gather(ACC, AL, b, lane)
                gather(P, PL, b, lane)
                OT[lane], OX[lane], OU[lane], MT[lane] = OUT_T[b], OUT_X[b], OUT_U[b], META[b]
            ks = K_BLOCK[blk]
            run_lanes(XL, DL, AL, PL, LAY, ks, ks + n, dt, _NEVER, OT, OX, OU, MT, NU, nb, 0, 1)
            if NU[0, 0] != 0.0:  # the rows differ in a loop bound: the scalar path
                S = np.empty(max(1, LAY[n_view]))
                work = np.empty((5, nX))
                for lane in range(nb):
                    b, k = ROWS[blk, lane], K_ROW[blk, lane]
                    run_one(X[b], D[b], ACC[b], P[b], LAY, k, k + n, dt, _NEVER, OUT_T[b],
                            OUT_X[b], OUT_U[b], META[b], S, work[0], work[1], work[2],
                            work[3], work[4])
                reruns += 1
                continue
            for lane in range(nb):
                b = ROWS[blk, lane]
                before = META[b].copy()
                scatter(XL, X, b, lane)
                scatter(DL, D, b, lane)
                scatter(AL, ACC, b, lane)
                OUT_T[b], OUT_X[b], OUT_U[b], META[b] = OT[lane], OX[lane], OU[lane], MT[lane]
                if before[META_STATUS] == 0.0:  # it ran: from its own step, not the block's
                    own_step(META[b], OUT_T[b], before, K_ROW[blk, lane] - ks, dt)
        return reruns

    _DRIVERS[key] = run_lane_blocks
    return run_lane_blocks


_HELPERS: list = []


def _lane_helpers():
    """The lane driver's compiled helpers (compiled once per process, for every kernel)."""
    if _HELPERS:
        return _HELPERS
    import numba

    from .loop import META_DIV_TIME, META_N_SAVED, META_STATUS, META_STEPS

    @numba.njit(nogil=True, inline="always")
    def gather(T, TL, b, lane):  # row b of a table into lane ``lane`` of its lane table
        for j in range(T.shape[1]):
            TL[0, j, lane] = T[b, j]

    @numba.njit(nogil=True, inline="always")
    def scatter(TL, T, b, lane):
        for j in range(T.shape[1]):
            T[b, j] = TL[0, j, lane]

    @numba.njit(nogil=True, inline="always")
    def own_step(meta, out_t, before, shift, dt):
        """A row's meta row and saved time at its own step, ``shift`` steps past the
        block's (run_one: k steps, a failed step's (k + 1) dt, its sample's k dt, a stop's
        sample at the steps' time)."""
        steps = meta[META_STEPS] + shift
        meta[META_STEPS] = steps
        if meta[META_STATUS] != 0.0:  # it ended in this call
            if meta[META_DIV_TIME] != 0.0:  # a failed step
                meta[META_DIV_TIME] = (steps + 1.0) * dt
            if meta[META_N_SAVED] > before[META_N_SAVED]:  # the sample where it ended
                out_t[int(meta[META_N_SAVED]) - 1] = steps * dt

    _HELPERS.extend((gather, scatter, own_step))
    return _HELPERS
