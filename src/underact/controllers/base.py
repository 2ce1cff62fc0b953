"""What every controller part shares: its nominal plant, its normal form, its state.

A controller's law is written once, as the compiled hook ``law(t, x, z, w, p, dw, scratch)``
(see :mod:`underact.parts`). The Python methods ``control`` and ``state_derivative`` call
that same compiled law, so a result computed in Python and one from the kernel agree.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from ..registry import plant_for

__all__ = ["ControllerBase", "HeldLaw", "check_part_class"]


def check_part_class(obj, what: str) -> None:
    """Refuse a part whose class overrides a Python method but inherits the compiled hooks.

    The kernel runs the compiled hooks only; a subclass that changes ``control()`` in Python
    without its own ``hooks`` would be silently ignored there.
    """
    cls = type(obj)
    if "hooks" in cls.__dict__:
        return
    for base in cls.__mro__[1:]:
        if "hooks" in base.__dict__:
            for meth in ("control", "state_derivative", "dynamics", "to_normal"):
                if meth in cls.__dict__ and meth in dir(base):
                    raise ConfigError(
                        f"{what}: {cls.__name__} overrides {meth}() but inherits the compiled "
                        f"hooks of {base.__name__}; the simulation runs the compiled law, so "
                        f"give {cls.__name__} its own `hooks` (see underact.parts)")
            return


class ControllerBase:
    """Base of the built-in controllers. Subclasses set ``hooks``, ``packed()``, ``n_states``."""

    hooks = None  # set by each subclass
    kind = "controller"

    def __init__(self, nominal, name: str):
        self.nominal_plant = plant_for(nominal)
        self.nominal = self.nominal_plant.params
        self.normal_form = self.nominal_plant.normal_form()
        self.name = name

    # --- state ------------------------------------------------------------------------------
    @property
    def n_states(self) -> int:
        """Number of controller states (0: a static law)."""
        return 0

    def initial_state(self) -> np.ndarray:
        """w(0): zeros, shape (n_states,)."""
        return np.zeros(self.n_states)

    def scratch_size(self) -> int:
        """Work space of the ``law`` hook, in float64 entries (none by default)."""
        return 0

    def check_reasons(self) -> dict:
        """Messages of the status codes the ``check`` hook may return."""
        return {}

    def final_metrics(self, w: np.ndarray) -> dict:
        """Metrics of the controller's final state (a row's columns); none by default."""
        return {}

    def to_dict(self) -> dict:
        """The configuration saved with a run: ``kind`` and ``name``."""
        return {"kind": self.kind, "name": self.name}

    # --- evaluation through the compiled law -------------------------------------------------
    def evaluate(self, t, x, w=None) -> tuple[np.ndarray, np.ndarray]:
        """(u, w') of the compiled law at states x (..., n) and controller states w (..., m)."""
        x = np.asarray(x, dtype=np.float64)
        batch = x.shape[:-1]
        xs = x.reshape(-1, x.shape[-1])
        ws = (np.broadcast_to(self.initial_state(), batch + (self.n_states,)) if w is None
              else np.broadcast_to(np.asarray(w, dtype=np.float64), batch + (self.n_states,)))
        ws = np.ascontiguousarray(ws.reshape(len(xs), self.n_states))
        p = self.packed()
        nf_p = self.normal_form.packed()
        z = np.empty(self.normal_form.n)
        scratch = np.empty(max(1, self.scratch_size()))
        u = np.empty(len(xs))
        dw = np.empty((len(xs), self.n_states))
        law, to_normal = self.hooks["law"], self.normal_form.hooks["to_normal"]
        self.normal_form.to_normal(xs)  # raises NormalFormError outside the domain
        for i in range(len(xs)):
            xi = np.ascontiguousarray(xs[i])
            to_normal(xi, nf_p, z)
            u[i] = law(float(t), xi, z, ws[i], p, dw[i], scratch)
        return u.reshape(batch), dw.reshape(batch + (self.n_states,))

    def control(self, t, x, w=None) -> np.ndarray:
        """u at states x (controller state w; the initial state by default)."""
        return self.evaluate(t, x, w)[0]

    def state_derivative(self, t, x, w=None) -> np.ndarray:
        """w' at states x."""
        return self.evaluate(t, x, w)[1]


class HeldLaw:
    """A controller sampled and held, outside the generic kernel (the MuJoCo loop, the
    Gymnasium policy): ``law(t, y, w) -> (u, w')`` evaluates its compiled law on the state it
    sees, and :meth:`advance` integrates its own state w over a hold of ``h`` seconds by RK4
    with that state held."""

    def __init__(self, controller):
        self.controller = controller
        self._law = controller.hooks["law"]
        self._to_normal = controller.normal_form.hooks["to_normal"]
        self._p = controller.packed()
        self._nf_p = controller.normal_form.packed()
        self._z = np.empty(controller.normal_form.n)
        self._scratch = np.empty(max(1, controller.scratch_size()))
        self._dw = np.empty(controller.n_states)

    def __call__(self, t, y, w) -> tuple[float, np.ndarray]:
        """(u, w') at time t, seen state y (contiguous float64) and controller state w."""
        self._to_normal(y, self._nf_p, self._z)
        u = self._law(t, y, self._z, np.ascontiguousarray(w), self._p, self._dw,
                      self._scratch)
        return u, self._dw.copy()

    def advance(self, t, y, w, h, k1) -> np.ndarray:
        """w after a hold of h from t with y held; ``k1`` is w' at (t, y, w), from the call
        that gave the held u."""
        if not w.size:
            return w
        k2 = self(t + h / 2, y, w + h / 2 * k1)[1]
        k3 = self(t + h / 2, y, w + h / 2 * k2)[1]
        k4 = self(t + h, y, w + h * k3)[1]
        return w + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
