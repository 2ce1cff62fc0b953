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
the tables and scattered back (its ``step_rows``, compiled and cached with the lane kernel:
a new process loads it instead of compiling it again). The lane kernel steps all the runs
of a block over the same step numbers, while each row has its own; so the lanes are taken
only where no stepped part reads the step or the time (:func:`reads_time`), the plant's and
elements' hooks of the library among them; then a row's path through the loop depends on
its step only through ``k_start == 0`` (a run's first step), and the rows are blocked by
that. The step counts, failure times and saved times in the tables are each row's own, on
either path.
"""

from __future__ import annotations

import dis
import inspect

import numpy as np

from ..errors import ConfigError
from ..parts import CONTRACT

__all__ = ["ExternalStepper", "reads_time"]

_NEVER = 2**62  # a save period no run reaches: a stepped row keeps no trajectory


class ExternalStepper:
    """The engine's loop for n rows (environments, or the plants of software-in-the-loop
    runs): the kernel of the plant with the input as an
    :class:`~underact.elements.external_input.ExternalInput` (then ``elements``, e.g. the
    motor), no controller and no disturbance; its tables, one row each; and a driver that
    runs each row from its own step (its own time): the kernel's ``step_each``, or its lane
    kernel's ``step_rows``.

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
        timed = [] if width == 1 else [h for h in (type(plant).hooks, *(type(e).hooks for e in els))
                                       if reads_time(h)]
        if timed:
            if lanes is not None:
                raise ConfigError(f"lanes: {lanes} runs per vector cannot step this plant: its "
                                  f"{timed[0].kind} reads the step or the time, and a block's "
                                  f"rows step from their own; choose None or 1 (scalar)")
            width = 1
        self.width = width
        self.scalar_reruns = 0  # blocks the lane stepper ran on the scalar path (a loop bound)
        if width == 1:
            self.run = self.kernel.step_each  # compiled into the kernel's module, and cached
        else:
            lk = K.build_lane_kernel(spec, width)
            self.block = lk.width  # rows per block: BLOCK_VECTORS vectors of width rows
            self.run = lk.step_rows  # compiled into the lane kernel's module, and cached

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
            self.run(self.X, self.D, self.ACC, self.P, self.LAY, k0, n, self.dt, _NEVER,
                     self.out_t, self.out_X, self.out_u, self.META, idx)
            return
        rows, k_rows, k_block = _blocks(idx, k0, self.block)
        flags = np.zeros((rows.shape[0], 1))
        self.run(self.X, self.D, self.ACC, self.P, self.LAY, rows, k_rows, k_block, n, self.dt,
                 _NEVER, self.out_t, self.out_X, self.out_u, self.META, flags)
        redo = flags[:, 0] != 0.0  # blocks whose rows differ in a loop bound, left alone
        if redo.any():
            again = rows[redo]
            live = again >= 0
            self.kernel.step_each(self.X, self.D, self.ACC, self.P, self.LAY,
                                  k_rows[redo][live], n, self.dt, _NEVER, self.out_t,
                                  self.out_X, self.out_u, self.META, again[live])
            self.scalar_reruns += int(redo.sum())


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
