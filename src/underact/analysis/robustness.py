"""Robustness of a design to parametric uncertainty, through its linearised closed loop.

The controller builds z with the *nominal* normal form (eq. 7, ``a_nom = (J + m l^2)/(m l L)``
for the rotary pendulum). On a true plant with ``a_true != a_nom`` the controller's ``z_2``
is not free of the input (docs/normal_form.md, "The input leak"):

    d z_2'/du = b_2 + a_nom b_4 / cos(phi) = m l L (a_true - a_nom) / Delta,

so the chain structure (8) that the design presumes fails: part of ``u`` acts in the second
equation. Whether this destroys stability near upright is a question about one matrix, the
Jacobian at the origin of the *true* plant closed with the controller's *compiled* law:

    f(x) = plant_true.dynamics(0, x, u(x)),   u(x) = controller.control(0, x, w=0),
    J    = df/dx (0)                            (central differences),

with the controller's own state (the adaptive weights Theta_hat of eq. 55) frozen at 0, so
Theta_hat does not enter. The paper does no such analysis; it claims robustness through the
unmatched/matched terms ``d_i`` of eq. (9), which under a wrong ``a`` miss a term in ``u``.

Even on the nominal plant the linearised ``tau = 0`` loop is not exactly the design's linear
analog (``underact.controllers.design.linear_analog_matrix``): the chain scaling makes rows
1..n-1 the unit chain, but the law (51) does not cancel the drift ``f_4`` of
``z_4' = phi_n u + f_4`` (eq. 8), whose linear part ``A[3, 2] z_3`` stays in the last row.
The poles this moves, and where on the QUBE's +-20 % box the loop loses stability, are
measured in docs/normal_form.md ("The input leak under parametric uncertainty").

What is linearised
------------------
* :class:`~underact.controllers.finite_time.FiniteTimeController` with ``tau < 0`` (or the
  paper's ``tau = None``): the fractional law of eq. (14)/(51) is not differentiable at the
  origin (``spow(w_k, 1/q_k)`` has an infinite or zero slope there). The analysis uses its
  *linear analog*: the same design with ``tau = 0`` (``design.with_(tau=0.0)``), i.e. the
  ``backstepping`` law on the same scaled chain. A Hurwitz analog gives local finite-time
  stability of the homogeneous law on the *nominal* chain (Bhat & Bernstein 2005); on a
  perturbed plant the leak term is of degree 0, not homogeneous of the law's degree, so the
  analog's stability is evidence, not a proof, for the fractional law.
* A finite-time design with ``tau = 0``, LQR, sliding mode (whose boundary layer makes the law
  linear near ``s = 0``), or any controller with ``control(t, x, w)``: linearised as it is.
* A :class:`~underact.controllers.wrapped.Wrapped` controller whose elements are all
  :class:`~underact.elements.saturation.Saturation`: a saturation is the identity near
  ``u = 0`` and drops out. Other elements (a hold, a delay) are not static maps of ``x``
  and are refused.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from ..controllers.finite_time import FiniteTimeController, FiniteTimeDesign
from ..controllers.wrapped import Wrapped, unwrap
from ..elements.saturation import Saturation
from ..errors import ConfigError
from ..registry import plant_for

__all__ = ["closed_loop_jacobian", "linear_analog_controller", "spectral_abscissa",
           "LinearAnalogReport", "linear_analog_report", "DivergencePrediction",
           "predicts_divergence", "box_vertices", "a_ratio_range"]

DEFAULT_EPS = 1e-6  # central-difference step on the plant state (rad, rad/s)
DEFAULT_LOG_STEP = 1e-4  # central-difference step on log(parameter) for the gradient


# --- the linearised closed loop -----------------------------------------------------------------
def linear_analog_controller(controller) -> tuple[object, str]:
    """The controller whose law is linearised, and a sentence saying what was linearised.

    Parameters
    ----------
    controller : controller
        Any controller with ``control(t, x, w)``; a ``Wrapped`` one with saturations only.

    Returns
    -------
    (controller, str)
        For a :class:`FiniteTimeController` with ``tau != 0`` (``tau = None`` included, the
        paper's ``-2/(4n+1)``), a new controller on the same nominal plant with the design's
        ``tau = 0`` (its linear analog; eq. 14/51 with every power 1). Otherwise the
        (unwrapped) controller itself.

    Raises
    ------
    ConfigError
        For a wrapped controller with an element other than a saturation, or an object
        without ``control``.
    """
    base, elements = unwrap(controller) if isinstance(controller, Wrapped) else (controller, ())
    for e in elements:
        if not isinstance(e, Saturation):
            raise ConfigError(f"controller: element {type(e).__name__} is not a static map of x; "
                              f"the closed-loop Jacobian handles saturations only")
    if not callable(getattr(base, "control", None)):
        raise ConfigError(f"controller: expected an object with control(t, x, w), got "
                          f"{type(base).__name__}")
    sat = " (saturation: identity near u = 0)" if elements else ""
    if isinstance(base, FiniteTimeController):
        tau = base.design.tau
        if tau is None or float(tau) != 0.0:
            analog = FiniteTimeController(base.design.with_(tau=0.0), base.nominal_plant,
                                          warn=False)
            ahat = ", a_hat frozen at each plant's a" if base.adapts_a else ""
            return analog, (f"linear analog of {base.name!r} (tau = "
                            f"{base.design.exponents[1] - 1:.4g} -> 0: eq. 14/51 with every "
                            f"power 1), Theta_hat = 0{ahat}{sat}")
        ahat = ", a_hat frozen at each plant's a" if base.adapts_a else ""
        return base, (f"{base.name!r} (tau = 0, linear backstepping law), Theta_hat = "
                      f"0{ahat}{sat}")
    return base, f"{getattr(base, 'name', type(base).__name__)!r} as compiled, state = 0{sat}"


def _probe_states(n: int, eps: float) -> np.ndarray:
    """The 2n states +-eps e_j, rows [+e_0, -e_0, +e_1, -e_1, ...]."""
    X = np.zeros((2 * n, n))
    for j in range(n):
        X[2 * j, j] = eps
        X[2 * j + 1, j] = -eps
    return X


def _adapts_a(ctrl) -> bool:
    return bool(getattr(ctrl, "adapts_a", False))


def _control_at(ctrl, X: np.ndarray, true_plant=None) -> np.ndarray:
    """u at the probe states, the controller's state frozen: Theta_hat = 0 and, for a design
    that adapts a, a_hat at the true plant's a (the estimator's limit)."""
    if _adapts_a(ctrl):
        if true_plant is None:
            raise ConfigError("a design that adapts a is linearised on a given true plant")
        w = ctrl.state_with_a_hat(plant_for(true_plant).normal_form().a)
    else:
        w = np.zeros(int(getattr(ctrl, "n_states", 0)))
    return np.asarray(ctrl.control(0.0, X, w), dtype=np.float64).reshape(len(X))


def _jacobian_from(plant, X: np.ndarray, U: np.ndarray, eps: float) -> np.ndarray:
    F = plant.dynamics(0.0, X, U)
    n = X.shape[1]
    return ((F[0::2] - F[1::2]) / (2.0 * eps)).T.reshape(n, n)


def _check_eps(eps) -> float:
    eps = float(eps)
    if not (math.isfinite(eps) and eps > 0):
        raise ConfigError(f"eps: must be finite and > 0, got {eps!r}")
    return eps


def closed_loop_jacobian(true_params, controller, eps: float = DEFAULT_EPS, *,
                         linearise: bool = True) -> np.ndarray:
    """Jacobian at the origin of the true plant closed with the controller's compiled law.

    ``f(x) = plant.dynamics(0, x, u(x))`` with ``u(x) = ctrl.control(0, x, w=0)``, by central
    differences of step ``eps`` on each plant state; the controller's own state (Theta_hat of
    eq. 55) is frozen at 0 and is not a state of the linearisation. ``u`` is computed through
    the nominal normal form (eq. 7) that the controller holds, the dynamics are the true
    plant's (eq. 60-61 for the rotary pendulum).

    Parameters
    ----------
    true_params : plant parameters or plant
        The simulated (true) plant; made a plant with :func:`underact.registry.plant_for`.
    controller : controller
        See :func:`linear_analog_controller` for what is linearised: a finite-time design
        with ``tau != 0`` is replaced by its ``tau = 0`` linear analog.
    eps : float
        Central-difference step (units of the state).
    linearise : bool
        True (default): a fractional finite-time law is replaced by its linear analog.
        False: ``controller`` is differenced as given; for a fractional law the result then
        depends on ``eps`` and means nothing.

    Returns
    -------
    ndarray (n, n)
        ``df/dx`` at ``x = 0`` in the plant's own coordinates (for the rotary pendulum
        ``[theta, theta', phi, phi']``). Its eigenvalues do not depend on the coordinates.
    """
    eps = _check_eps(eps)
    plant = plant_for(true_params)
    ctrl = linear_analog_controller(controller)[0] if linearise else unwrap(controller)[0]
    X = _probe_states(plant.n_states, eps)
    return _jacobian_from(plant, X, _control_at(ctrl, X, plant), eps)


def spectral_abscissa(A) -> float:
    """max Re(lambda) over the eigenvalues of A (< 0 exactly when A is Hurwitz)."""
    return float(np.max(np.linalg.eigvals(np.asarray(A, dtype=np.float64)).real))


def box_vertices(fields: tuple[str, ...], spread: float) -> list[dict]:
    """All 2^k factor dicts with each field at 1 - spread or 1 + spread."""
    return [dict(zip(fields, combo, strict=True))
            for combo in itertools.product((1.0 - spread, 1.0 + spread), repeat=len(fields))]


def a_ratio_range(nominal_params, spread: float, fields: tuple[str, ...] | None = None
                  ) -> tuple[float, float]:
    """(min, max) of ``a_true / a_nom`` over the box ``field in [1 - spread, 1 + spread] x nominal``.

    ``a`` is the normal form's constant (eq. 7; ``(J + m l^2)/(m l L)`` for the rotary pendulum).
    The extremes are searched from every vertex of the box by bounded L-BFGS-B in the log of
    the factors, because ``a`` need not be monotone in a field (in ``l`` it is not). A design
    with ``a_factor`` at or above the maximum gives the input leak into ``z_2'`` (module
    docstring) one sign, ``a_true - a_design <= 0``, on the whole box.
    """
    from scipy.optimize import minimize

    if not (math.isfinite(spread) and 0 <= spread < 1):
        raise ConfigError(f"spread: must lie in [0, 1), got {spread!r}")
    plant = plant_for(nominal_params)
    nominal = plant.params
    fields = tuple(plant.uncertain_fields if fields is None else fields)
    a_nom = _a_of(plant)
    if spread == 0:
        return 1.0, 1.0
    lo, hi = math.log(1 - spread), math.log(1 + spread)

    def ratio(v) -> float:
        f = dict(zip(fields, np.exp(v), strict=True))
        return _a_of(plant_for(nominal.perturbed(**f))) / a_nom

    out = []
    for sign in (1.0, -1.0):  # +1: minimise the ratio, -1: maximise it
        best = math.inf
        for v in box_vertices(fields, spread):
            x0 = np.log([v[f] for f in fields])
            r = minimize(lambda x, sg=sign: sg * ratio(x), x0, method="L-BFGS-B",
                         bounds=[(lo, hi)] * len(fields))
            best = min(best, float(r.fun))
        out.append(sign * best)
    return out[0], out[1]


# --- the report ---------------------------------------------------------------------------------
def _sorted_eigs(A: np.ndarray) -> np.ndarray:
    ev = np.linalg.eigvals(A)
    return ev[np.lexsort((ev.imag, ev.real))]


def _c(z: complex) -> list[float]:
    return [float(z.real), float(z.imag)]


@dataclass(frozen=True)
class LinearAnalogReport:
    """The linearised closed loops of one controller on a set of true plants and on a box.

    Attributes
    ----------
    controller : str
        Name of the controller that was analysed.
    linearised : str
        What was linearised (see :func:`linear_analog_controller`).
    fields : tuple of str
        The uncertain parameter fields (the plant type's ``uncertain_fields``).
    spread : float
        Half-width of the box, relative (vertices at ``1 +- spread``).
    factors : ndarray (N, k)
        Each sampled plant's field / nominal field.
    eigenvalues : ndarray (N, n), complex
        Eigenvalues of each sampled plant's closed-loop Jacobian, by increasing real part.
    abscissa : ndarray (N,)
        Spectral abscissa (max real part) of each; ``hurwitz = abscissa < 0``.
    a_ratio : ndarray (N,)
        ``a_true / a_nom`` of each sampled plant (the normal-form constant of eq. 7).
    nominal_eigenvalues : ndarray (n,)
        On the nominal plant.
    vertex_factors : ndarray (2^k, k), vertex_abscissa : ndarray (2^k,)
        The box's vertices and their spectral abscissae.
    gradient_at_worst_vertex, gradient_at_nominal : dict
        ``d abscissa / d log(field)`` (1/s per unit log) at the worst vertex and at nominal.
    a_log_sensitivity : dict
        ``d log a / d log(field)`` at nominal: the direction in which the leak grows.
    correlation_a_ratio : float
        Pearson correlation of ``abscissa`` with ``a_ratio`` over the sampled plants (nan
        for fewer than 2 plants or a constant column).
    """

    controller: str
    linearised: str
    fields: tuple
    spread: float
    a_nominal: float
    factors: np.ndarray
    eigenvalues: np.ndarray
    abscissa: np.ndarray
    a_ratio: np.ndarray
    nominal_eigenvalues: np.ndarray
    vertex_factors: np.ndarray
    vertex_abscissa: np.ndarray
    gradient_at_worst_vertex: dict
    gradient_at_nominal: dict
    a_log_sensitivity: dict
    correlation_a_ratio: float
    eps: float = DEFAULT_EPS
    extra: dict = field(default_factory=dict)

    # --- derived ---------------------------------------------------------------------------
    @property
    def hurwitz(self) -> np.ndarray:
        """Boolean per sampled plant: its linearised loop is Hurwitz (abscissa < 0)."""
        return self.abscissa < 0.0

    @property
    def n_plants(self) -> int:
        """Number of sampled plants."""
        return int(self.abscissa.size)

    @property
    def n_unstable(self) -> int:
        """Number of sampled plants whose linearised loop is not Hurwitz."""
        return int(np.count_nonzero(~self.hurwitz))

    @property
    def fraction_unstable(self) -> float:
        """Fraction of the sampled plants that are not Hurwitz (NaN without plants)."""
        return self.n_unstable / self.n_plants if self.n_plants else math.nan

    @property
    def worst_index(self) -> int:
        """Index of the sampled plant with the largest spectral abscissa."""
        return int(np.argmax(self.abscissa))

    @property
    def worst_abscissa(self) -> float:
        """Spectral abscissa (1/s) of the worst sampled plant."""
        return float(self.abscissa[self.worst_index])

    @property
    def worst_factors(self) -> dict:
        """The worst sampled plant's factors (field / nominal field), by field."""
        return dict(zip(self.fields, self.factors[self.worst_index].tolist(), strict=True))

    @property
    def nominal_abscissa(self) -> float:
        """Spectral abscissa (1/s) of the linearised loop on the nominal plant."""
        return float(np.max(self.nominal_eigenvalues.real))

    @property
    def worst_vertex_index(self) -> int:
        """Index of the box vertex with the largest spectral abscissa."""
        return int(np.argmax(self.vertex_abscissa))

    @property
    def worst_vertex(self) -> dict:
        """The worst vertex's factors (each ``1 +- spread``), by field."""
        return dict(zip(self.fields, self.vertex_factors[self.worst_vertex_index].tolist(),
                        strict=True))

    @property
    def worst_vertex_abscissa(self) -> float:
        """Spectral abscissa (1/s) at the worst vertex of the box."""
        return float(self.vertex_abscissa[self.worst_vertex_index])

    @property
    def gradient_alignment_with_a(self) -> float:
        """Cosine between the abscissa's gradient at the worst vertex and ``d log a``.

        Near 1: the parameter direction that breaks the loop is the one that raises
        ``a_true``, i.e. the input leak into z_2' (docs/normal_form.md).
        """
        g = np.array([self.gradient_at_worst_vertex[f] for f in self.fields])
        s = np.array([self.a_log_sensitivity[f] for f in self.fields])
        den = float(np.linalg.norm(g) * np.linalg.norm(s))
        return float(g @ s) / den if den > 0 else math.nan

    @property
    def n_unstable_vertices(self) -> int:
        """Number of box vertices whose linearised loop is not Hurwitz (abscissa >= 0)."""
        return int(np.count_nonzero(self.vertex_abscissa >= 0.0))

    def to_dict(self) -> dict:
        """Plain JSON-ready values (complex numbers as [re, im])."""
        return {
            "controller": self.controller, "linearised": self.linearised,
            "fields": list(self.fields), "spread": self.spread, "a_nominal": self.a_nominal,
            "eps": self.eps, "n_plants": self.n_plants, "n_unstable": self.n_unstable,
            "fraction_unstable": self.fraction_unstable,
            "nominal_eigenvalues": [_c(z) for z in self.nominal_eigenvalues],
            "nominal_abscissa": self.nominal_abscissa,
            "worst_plant": {"index": self.worst_index, "factors": self.worst_factors,
                            "abscissa": self.worst_abscissa,
                            "eigenvalues": [_c(z) for z in self.eigenvalues[self.worst_index]]},
            "worst_vertex": {"factors": self.worst_vertex,
                             "abscissa": self.worst_vertex_abscissa},
            "n_vertices": int(self.vertex_abscissa.size),
            "n_unstable_vertices": self.n_unstable_vertices,
            "gradient_at_worst_vertex": dict(self.gradient_at_worst_vertex),
            "gradient_at_nominal": dict(self.gradient_at_nominal),
            "a_log_sensitivity": dict(self.a_log_sensitivity),
            "gradient_alignment_with_a": self.gradient_alignment_with_a,
            "correlation_a_ratio": self.correlation_a_ratio,
            "plants": [{"factors": dict(zip(self.fields, f.tolist(), strict=True)),
                        "a_ratio": float(r), "abscissa": float(s), "hurwitz": bool(s < 0)}
                       for f, r, s in zip(self.factors, self.a_ratio, self.abscissa,
                                          strict=True)],
            **({"extra": dict(self.extra)} if self.extra else {}),
        }

    def describe(self) -> str:
        """A few lines for a person: stability over the draws and the box, and why."""
        def fmt(d):
            return ", ".join(f"{k} {v:.3g}" for k, v in d.items())

        ev = ", ".join(f"{z.real:.4g}" + (f"{z.imag:+.3g}j" if abs(z.imag) > 1e-9 else "")
                       for z in self.nominal_eigenvalues)
        lines = [
            f"Closed-loop Jacobian at the origin: {self.linearised}.",
            f"Nominal plant: eigenvalues {ev} (abscissa {self.nominal_abscissa:.4g} 1/s).",
            f"Sampled plants: {self.n_unstable}/{self.n_plants} "
            f"({100 * self.fraction_unstable:.1f} %) not Hurwitz; worst abscissa "
            f"{self.worst_abscissa:.4g} 1/s at plant {self.worst_index} ({fmt(self.worst_factors)}).",
            f"Box +-{100 * self.spread:g} % over {', '.join(self.fields)}: "
            f"{self.n_unstable_vertices}/{self.vertex_abscissa.size} vertices not Hurwitz; worst "
            f"abscissa {self.worst_vertex_abscissa:.4g} 1/s at {fmt(self.worst_vertex)}.",
            f"d abscissa / d log(field) at the worst vertex: {fmt(self.gradient_at_worst_vertex)}"
            f"; at nominal: {fmt(self.gradient_at_nominal)} (1/s).",
            f"d log a / d log(field): {fmt(self.a_log_sensitivity)}; cosine with the gradient at "
            f"the worst vertex {self.gradient_alignment_with_a:.3f}; correlation of the abscissa "
            f"with a_true/a_nom over the draws: r = {self.correlation_a_ratio:.3f}.",
        ]
        r = self.correlation_a_ratio
        if math.isfinite(r) and abs(r) > 0.5:
            side = "larger" if r > 0 else "smaller"
            lines.append(f"A {side} true a than the nominal one (the input leak into z_2', "
                         f"m l L (a_true - a_nom)/Delta) moves the loop toward instability.")
        return "\n".join(lines)


def _a_of(plant) -> float:
    return float(plant.normal_form().a)


def _controller_from(nominal, design_or_controller_factory):
    obj = design_or_controller_factory
    if isinstance(obj, FiniteTimeDesign):
        return FiniteTimeController(obj, nominal, warn=False)
    if isinstance(obj, type):  # a controller class: called as a factory
        return obj(nominal)
    if callable(getattr(obj, "control", None)) or isinstance(obj, Wrapped):
        return obj
    if callable(obj):
        return obj(nominal)
    raise ConfigError(f"design_or_controller_factory: expected a FiniteTimeDesign, a "
                      f"controller or a callable nominal -> controller, got {type(obj).__name__}")


def linear_analog_report(nominal_params, design_or_controller_factory, plants, *,
                         spread: float = 0.2, fields: tuple[str, ...] | None = None,
                         eps: float = DEFAULT_EPS,
                         log_step: float = DEFAULT_LOG_STEP) -> LinearAnalogReport:
    """Stability of the linearised closed loop over sampled true plants and a parameter box.

    Parameters
    ----------
    nominal_params : plant parameters
        What the controller knows (its normal form of eq. 7 and chain scaling come from it).
    design_or_controller_factory : FiniteTimeDesign, controller, or callable
        A design (built on ``nominal_params``), a controller already built on it, or a
        callable ``nominal_params -> controller``. A finite-time law with ``tau != 0`` is
        analysed through its ``tau = 0`` linear analog (see :func:`linear_analog_controller`).
    plants : list of plant parameters
        The true plants, e.g. ``random_plants(nominal, 300, spread=0.2, seed=...)``.
    spread : float
        Half-width of the box whose 2^k vertices are checked (fields at ``1 +- spread``).
    fields : tuple of str, optional
        The uncertain fields; the plant type's ``uncertain_fields`` by default.
    eps : float
        Central-difference step of the Jacobian.
    log_step : float
        Central-difference step on ``log(field)`` for the gradient of the abscissa. The
        abscissa is not differentiable where the rightmost eigenvalues collide; the step
        then gives a one-sided average.

    Returns
    -------
    LinearAnalogReport
    """
    eps = _check_eps(eps)
    if not (math.isfinite(spread) and 0 <= spread < 1):
        raise ConfigError(f"spread: must lie in [0, 1), got {spread!r}")
    nominal_plant = plant_for(nominal_params)
    nominal = nominal_plant.params
    fields = tuple(nominal_plant.uncertain_fields if fields is None else fields)
    ctrl0 = _controller_from(nominal, design_or_controller_factory)
    ctrl, what = linear_analog_controller(ctrl0)
    n = nominal_plant.n_states
    X = _probe_states(n, eps)
    # the law knows only the nominal plant: the same u for every plant, except that a design
    # adapting a is frozen at each plant's own a (where its estimator converges)
    U = None if _adapts_a(ctrl) else _control_at(ctrl, X)

    def jac(params) -> np.ndarray:
        plant = plant_for(params)
        return _jacobian_from(plant, X, U if U is not None else _control_at(ctrl, X, plant),
                              eps)

    def abscissa_at(factors: dict) -> float:
        return spectral_abscissa(jac(nominal.perturbed(**factors)))

    plants = list(plants)
    if not plants:
        raise ConfigError("plants: give at least one true plant")
    params = [plant_for(p).params for p in plants]
    factors = np.array([[getattr(p, f) / getattr(nominal, f) for f in fields] for p in params])
    eigs = np.array([_sorted_eigs(jac(p)) for p in params])
    absc = eigs.real.max(axis=1)
    a_nom = _a_of(nominal_plant)
    a_ratio = np.array([_a_of(plant_for(p)) / a_nom for p in params])

    verts = box_vertices(fields, spread)
    vf = np.array([[v[f] for f in fields] for v in verts])
    va = np.array([abscissa_at(v) for v in verts])
    worst_v = verts[int(np.argmax(va))]

    def gradient(at: dict) -> dict:
        g = {}
        for f in fields:
            up, dn = dict(at), dict(at)
            up[f] = at.get(f, 1.0) * math.exp(log_step)
            dn[f] = at.get(f, 1.0) * math.exp(-log_step)
            g[f] = (abscissa_at(up) - abscissa_at(dn)) / (2 * log_step)
        return g

    def a_sens(f: str) -> float:
        up = _a_of(plant_for(nominal.perturbed(**{f: math.exp(log_step)})))
        dn = _a_of(plant_for(nominal.perturbed(**{f: math.exp(-log_step)})))
        return (math.log(up) - math.log(dn)) / (2 * log_step)

    if absc.size >= 2 and np.std(absc) > 0 and np.std(a_ratio) > 0:
        r = float(np.corrcoef(absc, a_ratio)[0, 1])
    else:
        r = math.nan
    return LinearAnalogReport(
        controller=str(getattr(unwrap(ctrl0)[0], "name", type(ctrl0).__name__)),
        linearised=what, fields=fields, spread=float(spread), a_nominal=a_nom,
        factors=factors, eigenvalues=eigs, abscissa=absc, a_ratio=a_ratio,
        nominal_eigenvalues=_sorted_eigs(jac(nominal)), vertex_factors=vf,
        vertex_abscissa=va, gradient_at_worst_vertex=gradient(worst_v),
        gradient_at_nominal=gradient({}), a_log_sensitivity={f: a_sens(f) for f in fields},
        correlation_a_ratio=r, eps=eps)


# --- against measured outcomes ------------------------------------------------------------------
@dataclass(frozen=True)
class DivergencePrediction:
    """Confusion matrix of "linear analog unstable" against a batch's measured outcome.

    ``counts[i, j]``: rows i = (unstable, stable) by the report (abscissa > threshold or
    not), columns j = (diverged, settled, neither) by the table (``neither``: the run did
    not diverge and did not settle within its horizon, e.g. a limit cycle).

    Attributes
    ----------
    sensitivity : float
        Fraction of the diverged runs whose analog is unstable.
    specificity : float
        Fraction of the settled runs whose analog is stable.
    accuracy : float
        Fraction of the runs that diverged or settled and are predicted right.
    mismatches : tuple of int
        Run indices that diverged with a stable analog or settled with an unstable one.
    mismatch_abscissa : tuple of float
        Their spectral abscissae (how close to the boundary they are).
    """

    counts: np.ndarray
    threshold: float
    mismatches: tuple
    mismatch_abscissa: tuple

    ROWS = ("unstable", "stable")
    COLS = ("diverged", "settled", "neither")

    def count(self, predicted: str, measured: str) -> int:
        """Number of runs with verdict ``predicted`` (``"unstable"`` or ``"stable"``) and
        outcome ``measured`` (``"diverged"``, ``"settled"`` or ``"neither"``)."""
        return int(self.counts[self.ROWS.index(predicted), self.COLS.index(measured)])

    @property
    def n_diverged(self) -> int:
        """Number of runs that diverged."""
        return int(self.counts[:, 0].sum())

    @property
    def n_settled(self) -> int:
        """Number of runs that settled."""
        return int(self.counts[:, 1].sum())

    @property
    def sensitivity(self) -> float:
        """Fraction of the diverged runs whose analog is unstable (NaN if none diverged)."""
        d = self.n_diverged
        return self.count("unstable", "diverged") / d if d else math.nan

    @property
    def specificity(self) -> float:
        """Fraction of the settled runs whose analog is stable (NaN if none settled)."""
        s = self.n_settled
        return self.count("stable", "settled") / s if s else math.nan

    @property
    def accuracy(self) -> float:
        """Fraction of the runs that diverged or settled whose verdict was right (NaN if
        there are none)."""
        t = self.n_diverged + self.n_settled
        right = self.count("unstable", "diverged") + self.count("stable", "settled")
        return right / t if t else math.nan

    def to_dict(self) -> dict:
        """JSON-ready counts with their row and column labels, the rates and the mismatches."""
        return {"rows": list(self.ROWS), "cols": list(self.COLS),
                "counts": self.counts.astype(int).tolist(), "threshold": self.threshold,
                "sensitivity": self.sensitivity, "specificity": self.specificity,
                "accuracy": self.accuracy, "mismatches": list(self.mismatches),
                "mismatch_abscissa": list(self.mismatch_abscissa)}

    def describe(self) -> str:
        """The confusion matrix as text, with sensitivity, specificity and accuracy."""
        head = f"{'':>10}" + "".join(f"{c:>10}" for c in self.COLS)
        rows = [f"{r:>10}" + "".join(f"{int(v):>10}" for v in self.counts[i])
                for i, r in enumerate(self.ROWS)]
        return "\n".join([head, *rows,
                          f"sensitivity {self.sensitivity:.3f} (diverged with unstable analog), "
                          f"specificity {self.specificity:.3f} (settled with stable analog), "
                          f"accuracy {self.accuracy:.3f}; {len(self.mismatches)} mismatches"])


def predicts_divergence(report: LinearAnalogReport, table, *,
                        threshold: float = 0.0) -> DivergencePrediction:
    """Compare the report's stability verdicts with a batch's ``diverged``/``settled`` columns.

    Parameters
    ----------
    report : LinearAnalogReport
        Built on the same true plants, in the same order, as the batch.
    table : RunTable (or a mapping with ``"diverged"`` and ``"settled"`` columns)
        e.g. ``simulate(plants, ctrl, x0, t_final=15.0, stop_on_settle=True)``.
    threshold : float
        An analog counts as unstable when its spectral abscissa exceeds this (1/s).

    Returns
    -------
    DivergencePrediction
    """
    diverged = np.asarray(table["diverged"], dtype=bool)
    settled = np.asarray(table["settled"], dtype=bool) & ~diverged
    if diverged.shape != report.abscissa.shape:
        raise ConfigError(f"table: {diverged.size} runs, the report has {report.n_plants} plants")
    unstable = report.abscissa > threshold
    measured = np.where(diverged, 0, np.where(settled, 1, 2))
    counts = np.zeros((2, 3), dtype=np.int64)
    for i, pred in enumerate((unstable, ~unstable)):
        for j in range(3):
            counts[i, j] = np.count_nonzero(pred & (measured == j))
    bad = np.flatnonzero((diverged & ~unstable) | (settled & unstable))
    return DivergencePrediction(counts=counts, threshold=float(threshold),
                                mismatches=tuple(int(i) for i in bad),
                                mismatch_abscissa=tuple(float(report.abscissa[i]) for i in bad))
