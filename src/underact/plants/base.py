"""What the built-in plants of the class share: two degrees of freedom, q = (q_a, q_u), the
state [q_a, q_a', q_u, q_u'], the input on q_a and the disturbance on q_u (eq. 1-5).

A subclass gives its parameter class, the physics (``mass_matrix``, ``bias``,
``potential`` and ``accelerations``, the last one the source its compiled ``rhs`` hook is
built from) and its table of states; everything derived from those lives here once.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from ..errors import ConfigError

__all__ = ["ManipulatorPlant", "perturbed_copy", "fields_dict"]


def perturbed_copy(params, factors: dict, allowed: tuple):
    """A copy of a frozen parameter dataclass with the fields in ``factors`` multiplied by
    their factors (each finite and > 0, each field one of ``allowed``), named "... (perturbed)"."""
    import math
    from dataclasses import replace

    for k, v in factors.items():
        if k not in allowed:
            raise ValueError(f"perturbed: unknown numeric field {k!r}")
        if not math.isfinite(v) or v <= 0:
            raise ValueError(f"perturbed: factor for {k} must be finite and > 0, got {v!r}")
    new = {k: getattr(params, k) * v for k, v in factors.items()}
    return replace(params, **new, name=f"{params.name} (perturbed)")


def fields_dict(params) -> dict:
    """Every field of a parameter dataclass by name, as its class takes them."""
    from dataclasses import fields

    return {f.name: getattr(params, f.name) for f in fields(params)}


class ManipulatorPlant:
    """Base of a two-link plant with one input; methods take states of shape (..., 4)."""

    params_class: ClassVar[type]
    kind: ClassVar[str]
    state_names: ClassVar[tuple[str, ...]]
    angle_name: ClassVar[str]  # the unactuated angle, for the normal form's messages
    n_inputs = 1
    position_indices = (0, 2)  # q_a, q_u
    input_name = "u"

    def __init__(self, params):
        if not isinstance(params, self.params_class):
            raise ConfigError(f"plant: expected {self.params_class.__name__}, got "
                              f"{type(params).__name__}")
        self.params = params

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params!r})"

    @property
    def n_states(self) -> int:
        """Number of plant states: 4, ``[q_a, q_a', q_u, q_u']``."""
        return 4

    def packed(self) -> np.ndarray:
        """The parameters' packed vector for the ``rhs`` hook (``params.as_array()``)."""
        return self.params.as_array()

    def to_dict(self) -> dict:
        """``kind`` and every parameter field: what :meth:`from_dict` reads."""
        return {"kind": self.kind, **self.params.to_dict()}

    @classmethod
    def from_dict(cls, d: dict, nominal=None):
        """The plant of :meth:`to_dict` (``nominal`` is not used); a missing or unknown field
        is a ConfigError."""
        d = {k: v for k, v in d.items() if k != "kind"}
        try:
            return cls(cls.params_class(**d))
        except TypeError as exc:
            raise ConfigError(f"plant: {exc}") from None

    def perturbed(self, **factors: float):
        """A plant of the same type with parameter fields multiplied by ``factors``
        (e.g. ``m=1.25``)."""
        return type(self)(self.params.perturbed(**factors))

    def normal_form(self):
        """The normal form of eq. (7) built from these (nominal) parameters."""
        from ..normal_forms.shape_variable import ShapeVariableNormalForm

        return ShapeVariableNormalForm(a=self.params.a, actuated=0, unactuated=2,
                                       angle_name=self.angle_name)

    def _check_x(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        if x.shape[-1:] != (4,):
            raise ValueError(f"x: expected shape (..., 4) = [{', '.join(self.state_names)}], "
                             f"got {x.shape}")
        return x

    # --- manipulator form ---------------------------------------------------------------------
    def input_matrix(self, x) -> np.ndarray:
        """B(q): the input acts on the actuated coordinate, shape (..., 2)."""
        x = self._check_x(x)
        B = np.zeros(x.shape[:-1] + (2,))
        B[..., 0] = 1.0
        return B

    def disturbance_matrix(self, x) -> np.ndarray:
        """E(q): F_d acts on the unactuated coordinate, shape (..., 2)."""
        x = self._check_x(x)
        E = np.zeros(x.shape[:-1] + (2,))
        E[..., 1] = 1.0
        return E

    def energy(self, x) -> np.ndarray:
        """Total energy ``q'^T M q' / 2 + V(q)``; constant when unforced and undamped."""
        x = self._check_x(x)
        qd = x[..., [1, 3]]
        kinetic = 0.5 * np.einsum("...i,...ij,...j->...", qd, self.mass_matrix(x), qd)
        return kinetic + self.potential(x)

    def input_gains(self, x) -> tuple[np.ndarray, np.ndarray]:
        """(b2, b4) of eq. (60): d q_a''/du and d q_u''/du at the configurations of x."""
        x = self._check_x(x).copy()
        x[..., [1, 3]] = 0.0
        d = self.dynamics(0.0, x, 1.0) - self.dynamics(0.0, x, 0.0)
        return d[..., 1], d[..., 3]

    # --- dynamics -----------------------------------------------------------------------------
    def dynamics(self, t, x, u, fd=0.0) -> np.ndarray:
        """x' = f(t, x, u) of eq. (60): ``[q_a', q_a'', q_u', q_u'']``, shape (..., 4)."""
        del t  # time-invariant; kept for the uniform signature f(t, x, u, ...)
        x = self._check_x(x)
        qa_dd, qu_dd = self.accelerations(x, np.asarray(u, float), np.asarray(fd, float))
        return np.stack(np.broadcast_arrays(x[..., 1], qa_dd, x[..., 3], qu_dd), axis=-1)

    def to_nlsys(self, name: str | None = None):
        """The plant as a python-control ``NonlinearIOSystem``: states
        :attr:`state_names`, inputs ``u`` (the actuated force or torque) and ``F_d`` (the
        disturbance on the unactuated coordinate), the full state as output. Linearize it
        with ``sys.linearize(np.zeros(4), [0, 0])`` (upright) or simulate it with
        ``control.input_output_response``."""
        import control

        def update(t, x, u, params):
            return self.dynamics(t, np.asarray(x, float), float(u[0]), float(u[1]))

        return control.nlsys(update, None, states=list(self.state_names),
                             inputs=[self.input_name, "F_d"], outputs=list(self.state_names),
                             name=name or getattr(self.params, "name", type(self).__name__))

    def linearize(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, B) of the linearization at the upright equilibrium x = 0, u = 0 (central
        differences of ``dynamics``)."""
        eps = 1e-6
        A = np.zeros((4, 4))
        for j in range(4):
            dx = np.zeros(4)
            dx[j] = eps
            A[:, j] = (self.dynamics(0, dx, 0.0) - self.dynamics(0, -dx, 0.0)) / (2 * eps)
        B = ((self.dynamics(0, np.zeros(4), eps) - self.dynamics(0, np.zeros(4), -eps))
             / (2 * eps))[:, None]
        return A, B
