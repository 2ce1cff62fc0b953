"""The engine's run loop stepped from outside: plants under an input set between calls.

:class:`ExternalStepper` is the kernel of a plant whose input is an
:class:`~underact.elements.external_input.ExternalInput` (then the elements given, e.g. the
DC motor), with no controller and no disturbance, run by the engine's own loop
(:func:`underact.simulation.loop.run_one`) for a number of steps at a time, each row from its
own step. The Gymnasium environments (:mod:`underact.envs`) and the software-in-the-loop
runs of an exported controller (:mod:`underact.export.sil`) step their plants with it.
"""

from __future__ import annotations

import numpy as np

from ..parts import FASTMATH

__all__ = ["ExternalStepper"]

_DRIVERS: dict = {}
_NEVER = 2**62  # a save period no run reaches: a stepped row keeps no trajectory


class ExternalStepper:
    """The engine's loop for n rows (environments, or the plants of software-in-the-loop
    runs): the kernel of the plant with the input as an
    :class:`~underact.elements.external_input.ExternalInput` (then ``elements``, e.g. the
    motor), no controller and no disturbance; its tables, one row each; and a driver that
    runs each row from its own step (its own time)."""

    def __init__(self, plant, elements: list, n: int, dt: float):
        from ..disturbances.sine import SineDisturbance
        from ..elements.external_input import ExternalInput
        from . import kernel as K

        els = [ExternalInput(), *elements]
        none = SineDisturbance()  # amplitude 0: no force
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
        self.run = _driver(self.kernel)

    def reset(self, i: int, x0, p_plant) -> None:
        """Row i from state x0 on a plant of packed parameters p_plant, input 0."""
        self.X[i] = x0
        self.P[i, :self.n_p] = p_plant
        self.D[i, 0] = 0.0
        self.META[i] = 0.0

    def step(self, idx, actions, k0, n: int) -> None:
        """Rows idx, each from its step k0 for n steps, under their inputs ``actions``."""
        self.D[idx, 0] = actions
        self.run(self.X, self.D, self.ACC, self.P, self.LAY, np.asarray(k0, np.int64), n,
                 self.dt, self.out_t, self.out_X, self.out_u, self.META,
                 np.asarray(idx, np.int64))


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
