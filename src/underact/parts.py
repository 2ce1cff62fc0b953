"""The parts of a closed loop and their declared interfaces.

A simulation is assembled from parts, each a Python object with a compiled (numba) side:
its class's ``hooks``, a :class:`Hooks` of its kind. The hooks of each kind, their
arguments and what they return are declared once, in :data:`CONTRACT`, and checked when a
part class declares them (``hooks = Hooks("element", {...})`` in the class body): a missing,
unknown or misspelt hook, a function not compiled with :func:`hook`, or one with the wrong
number of arguments is a ConfigError there, naming the hook and its expected signature.

==============  ===========================================================================
part            compiled hooks (scalar code, one run; arrays are 1-D float64 views)
==============  ===========================================================================
plant           ``rhs(t, x, u, fd, p, dx)``: writes x' into dx
normal form     ``in_domain(x, p) -> bool``; ``to_normal(x, p, z)``: writes z (eq. 7)
controller      ``law(t, x, z, w, p, dw, scratch) -> u``: the control and w' together;
                ``check(w, p) -> int``: 0, or a status code >= 16 naming a divergence
disturbance     ``force(t, p) -> fd``: generalised force on the unactuated coordinate
element         ``sample(k, t, u, x, c, d, p)``: at step boundaries, may update its discrete
                state d; ``apply(t, u, x, c, d, p, dc) -> (u_out, flag)`` on every
                evaluation (c: its continuous state, dc: c'); flag = 1.0 when it is
                limiting (e.g. saturated)
sensor          ``measure(k, t, x, d, p)``: at step boundaries, writes what the controller
                sees into d[0:n] (n: the plant's states) from the true state x
observer        ``start(acc, p, t, X, u, u_cmd, flag)`` at t = 0;
                ``update(acc, p, t, dt, X, u, u_cmd, flag) -> bool`` after every accepted
                step (True asks the run to stop, e.g. once settled)
==============  ===========================================================================

``p`` is the part's packed parameter vector. Packing is positional and private: a part
builds it with :func:`pack` from the names of a dataclass's fields, and its compiled code
reads it through the index constants :func:`field_index` generated from the same names.
No code outside a part's own file reads its ``p[i]``.

The generic kernel (:mod:`underact.simulation.kernel`) knows none of the parts: it is
generated and compiled per combination of part types, and calls the hooks above.
"""

from __future__ import annotations

import functools
import inspect
import math
from collections import namedtuple
from dataclasses import dataclass, fields, is_dataclass
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from .errors import ConfigError

__all__ = ["Hooks", "HookSpec", "CONTRACT", "pack", "pack_values", "layout", "field_index",
           "Plant", "NormalForm", "Controller", "Element", "Sensor", "Observer", "Disturbance",
           "check_real", "sample_steps", "FASTMATH", "hook", "uniform", "wrap_pi", "wrap_angles",
           "TWO_PI", "STATUS_RUNNING", "STATUS_DOMAIN", "STATUS_NONFINITE", "STATUS_STOPPED",
           "STATUS_CONTROLLER"]

# Run status codes. Codes >= STATUS_CONTROLLER belong to a controller's check() hook.
STATUS_RUNNING = 0
STATUS_DOMAIN = 1  # the state left the normal form's domain
STATUS_NONFINITE = 2  # a state or the input stopped being finite
STATUS_STOPPED = 4  # an observer asked to stop (early exit once settled): not a divergence
STATUS_CONTROLLER = 16

# LLVM fast-math flags of every compiled part: contraction (FMA), reassociation, no signed
# zeros, reciprocal approximations; never "fast" (nnan/ninf would hide divergence checks).
FASTMATH = {"contract", "reassoc", "nsz", "arcp"}
FASTMATH_SOURCE = "{" + ", ".join(repr(f) for f in sorted(FASTMATH)) + "}"  # in generated code


def _is_finite(v):
    return math.isfinite(v)


def finite_check():
    """A compiled ``isfinite`` for fast-math code: a separate function without fast-math
    flags. Measured: under the four flags of FASTMATH together, numba's inline
    ``math.isfinite`` returns True for inf and nan (each flag alone does not), which hid
    every non-finite state from the loop's divergence check."""
    import numba

    return numba.njit(fastmath=False, _nrt=False)(_is_finite)


def hook(func=None, *, inline: bool = False):
    """Compile a part's hook: ``numba.njit`` with the project's fast-math flags and without
    reference counting (``_nrt=False``). ``@hook`` or ``@hook(inline=True)``.

    ``inline=True`` (numba's ``inline="always"``) puts the hook's code into each hook that
    calls it, on the scalar path: a call passes every array as seven values (data, shape,
    strides, ...), which costs more than the work of a small hook called in a loop
    (measured on the benchmark loop's scalar path: with the RBF's weighted sum inlined it ran
    at 1.12 times the speed of the commit before, as a call at 0.96; inlining the grid's
    expansion or the whole law made it about 20 % slower, so it is used where it was measured
    to pay). The lane path does not read it (the vectorizer writes its own lane versions).

    Not cached by numba on its own: numba's cache checks only the file of the function it
    compiles, so a hook calling a helper from another file (the law calls the RBF) would load
    stale machine code after that helper changed. The kernels built from the hooks are cached
    (:mod:`underact.simulation.kernel`), under a digest of the sources they reach
    (:mod:`underact.simulation.cache`).

    A hook never allocates (no ``np.empty``: it gets its work space as ``scratch``) and never
    keeps an array beyond the call, so numba's reference counting would only cost: an atomic
    increment and decrement for every array view (its measured cost: docs/architecture.md,
    "The parts and their hooks"). Slices inside a hook are free views.
    """
    import numba

    def compile_(f):
        return numba.njit(cache=False, fastmath=FASTMATH, _nrt=False,
                          inline="always" if inline else "never")(f)

    return compile_ if func is None else compile_(func)


TWO_PI = 2.0 * math.pi


def _wrap_pi(v):
    """v - 2 pi k in [-pi, pi] (either end at pi itself): the angle equal to v on the
    circle nearest 0."""
    return v - TWO_PI * math.floor(v / TWO_PI + 0.5)


wrap_pi = hook(_wrap_pi)


def _uniform(x):
    """x itself, declared the same in every run of a batch: a structural size or offset read
    from the parameters (a count of nodes, of levels, an offset into the work space).

    On the scalar path and in exported C it is x. On the lane path a value read from a lane
    array is one per run, and the vectorizer would treat it (and every offset computed from
    it) as varying: gathers and scatters instead of row loads and stores, branches split by
    lane. ``uniform(x)`` takes the first live lane's value instead and flags the block when
    another lane differs; a flagged block runs again on the scalar path, so the result is
    right either way. A loop bound or slice bound is made uniform the same way, without
    this call."""
    return x


uniform = hook(_uniform)


def wrap_angles(q):
    """Angles q (a number or an array) in (-pi, pi], in numpy: for code outside the kernels
    (the environments' observations, a software-in-the-loop run's verdict)."""
    return np.pi - np.mod(np.pi - q, 2.0 * np.pi)


@dataclass(frozen=True)
class HookSpec:
    """One hook of the contract: its name, its arguments and what it returns."""

    name: str
    args: tuple[str, ...]
    returns: str = ""

    def signature(self) -> str:
        """``name(a, b) -> r``, as the module docstring's table writes it."""
        return f"{self.name}({', '.join(self.args)})" + (f" -> {self.returns}"
                                                        if self.returns else "")


# The part contract: the hooks of each kind of part (the module docstring's table). The
# kernel (simulation/kernel.py) calls exactly these, with these arguments.
CONTRACT: dict[str, tuple[HookSpec, ...]] = {
    "plant": (HookSpec("rhs", ("t", "x", "u", "fd", "p", "dx")),),
    "normal form": (HookSpec("in_domain", ("x", "p"), "bool"),
                    HookSpec("to_normal", ("x", "p", "z"))),
    "controller": (HookSpec("law", ("t", "x", "z", "w", "p", "dw", "scratch"), "u"),
                   HookSpec("check", ("w", "p"), "int")),
    "disturbance": (HookSpec("force", ("t", "p"), "fd"),),
    "element": (HookSpec("sample", ("k", "t", "u", "x", "c", "d", "p")),
                HookSpec("apply", ("t", "u", "x", "c", "d", "p", "dc"), "(u_out, flag)")),
    "sensor": (HookSpec("measure", ("k", "t", "x", "d", "p")),),
    "observer": (HookSpec("start", ("acc", "p", "t", "X", "u", "u_cmd", "flag")),
                 HookSpec("update", ("acc", "p", "t", "dt", "X", "u", "u_cmd", "flag"),
                          "bool")),
}


def _positional_count(func) -> int | None:
    """The number of positional parameters of ``func`` (None with ``*args``, ``**kw``, a
    keyword-only parameter or a default: the kernel passes every argument by position)."""
    try:
        params = inspect.signature(func).parameters.values()
    except (TypeError, ValueError):
        return None
    if any(q.kind not in (q.POSITIONAL_ONLY, q.POSITIONAL_OR_KEYWORD)
           or q.default is not q.empty for q in params):
        return None
    return len(params)


@dataclass(frozen=True)
class Hooks:
    """The compiled functions of one part type, by hook name, checked against
    :data:`CONTRACT` for ``kind`` when the part class declares them."""

    kind: str
    functions: dict

    def __post_init__(self) -> None:
        if self.kind not in CONTRACT:
            raise ConfigError(f"Hooks: kind {self.kind!r} is not a kind of part; the kinds "
                              f"are {', '.join(repr(k) for k in CONTRACT)}")
        specs = {h.name: h for h in CONTRACT[self.kind]}
        expected = "; ".join(h.signature() for h in specs.values())
        where = self._where()
        if not isinstance(self.functions, dict):
            raise ConfigError(f"{self.kind} hooks{where}: give a dict of hook name -> compiled "
                              f"function ({expected})")
        for name in self.functions:
            if name not in specs:
                raise ConfigError(f"{self.kind} hooks{where}: {name!r} is not a hook of a "
                                  f"{self.kind}; its hooks are {expected}")
        for name, spec in specs.items():
            if name not in self.functions:
                raise ConfigError(f"{self.kind} hooks{where}: missing {spec.signature()}")
            f = self.functions[name]
            py = getattr(f, "py_func", None)
            if py is None:
                raise ConfigError(f"{self.kind} hook {name}{where}: {f!r} is not compiled; "
                                  f"decorate it with underact.parts.hook "
                                  f"({spec.signature()})")
            n = _positional_count(py)
            if n != len(spec.args):
                got = str(inspect.signature(py))
                raise ConfigError(f"{self.kind} hook {name}{where}: {py.__name__}{got} takes "
                                  f"{'other than positional arguments' if n is None else f'{n} arguments'}; "
                                  f"expected {spec.signature()} ({len(spec.args)} positional "
                                  f"arguments, no defaults)")

    def _where(self) -> str:
        mods = {getattr(getattr(f, "py_func", f), "__module__", None)
                for f in (self.functions.values() if isinstance(self.functions, dict) else ())}
        mods.discard(None)
        return f" (in {', '.join(sorted(mods))})" if mods else ""

    def __getitem__(self, name: str):
        return self.functions[name]


@functools.cache
def layout(label: str, names: tuple[str, ...]):
    """Index constants of a packed layout: ``layout("P", ("m", "l")).l == 1``.

    A namedtuple of ints (numba reads a global namedtuple as compile-time constants):
    ``lay._fields`` are the names, ``len(lay)`` the size. Made once per label and names (a
    new namedtuple class costs about 0.3 ms, which every ``packed()`` of a dataclass paid).
    """
    if len(set(names)) != len(names):
        raise ValueError(f"{label}: duplicate names in a packed layout")
    return namedtuple(f"{label}Layout", names)(*range(len(names)))


def field_index(cls, names: tuple[str, ...] | None = None):
    """The packed layout of a dataclass: its float fields in declaration order (or ``names``,
    which may include properties such as derived quantities)."""
    names = names or tuple(f.name for f in fields(cls) if f.type in ("float", float))
    return layout(cls.__name__, names)


def pack_values(lay, values: dict, extra=None) -> np.ndarray:
    """Packed float64 vector of ``values`` in the order of layout ``lay``, plus ``extra``."""
    missing = set(lay._fields) - set(values)
    if missing:
        raise ValueError(f"pack: missing values {sorted(missing)}")
    head = np.array([float(values[n]) for n in lay._fields], dtype=np.float64)
    if extra is None:
        return head
    return np.concatenate([head] + [np.asarray(e, dtype=np.float64).ravel() for e in extra])


def pack(obj, names: tuple[str, ...] | None = None, extra=None) -> np.ndarray:
    """Packed float64 vector of a dataclass's fields (the layout of :func:`field_index`),
    optionally followed by ``extra`` values (variable-length data such as RBF levels)."""
    if not is_dataclass(obj):
        raise TypeError(f"pack: expected a dataclass instance, got {type(obj).__name__}")
    lay = field_index(type(obj), names)
    head = np.array([float(getattr(obj, n)) for n in lay._fields], dtype=np.float64)
    if extra is None:
        return head
    return np.concatenate([head, np.asarray(extra, dtype=np.float64).ravel()])


def sample_steps(period: float, dt: float, what: str = "zero-order-hold period") -> int:
    """``period`` in integration steps of ``dt`` (s): a ConfigError naming ``what`` unless the
    period is a whole number (>= 1) of steps (every sampled part: holds, sensors, the rig)."""
    m = round(period / dt)
    if m < 1 or not math.isclose(m * dt, period, rel_tol=1e-9):
        raise ConfigError(f"{what}: must be a whole number of steps dt = {dt:g} s, got "
                          f"{period:g} s")
    return int(m)


def check_real(owner: str, name: str, v, *, lo: float = -math.inf, lo_open: bool = False,
               hi: float = math.inf) -> float:
    """``v`` as a float within a range, else a ConfigError naming ``owner name`` and the range."""
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
        raise ConfigError(f"{owner}{name}: expected a real number, got {type(v).__name__}")
    v = float(v)
    ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi
    if not ok:
        lo_txt = f"> {lo:g}" if lo_open else (f">= {lo:g}" if lo > -math.inf else "")
        hi_txt = f"<= {hi:g}" if hi < math.inf else ""
        rng = " and ".join(t for t in (lo_txt, hi_txt) if t)
        raise ConfigError(f"{owner}{name}: must be finite{' and ' + rng if rng else ''}, "
                          f"got {v!r}")
    return v


# --- the protocols -----------------------------------------------------------------------------
@runtime_checkable
class Plant(Protocol):
    """A mechanical plant of the paper's class (eq. 1-5), in manipulator form.

    ``params`` is a frozen dataclass; ``dynamics`` is the physics written once (the
    same arithmetic is compiled into ``hooks['rhs']``).

    The kernel calls ``hooks['rhs'](t, x, u, fd, p, dx)`` with ``p = packed()`` and x, dx of
    length ``n_states``. :func:`~underact.simulation.simulate.simulate` also reads
    ``state_names`` and ``state_units`` (one per state), ``position_indices`` (the
    configuration coordinates in x, which the standard observers measure), ``input_unit``
    and ``to_dict()``.
    """

    hooks: ClassVar[Hooks]
    state_names: ClassVar[tuple[str, ...]]
    state_units: ClassVar[tuple[str, ...]]
    position_indices: ClassVar[tuple[int, ...]]  # configuration coordinates in x
    input_name: ClassVar[str]
    input_unit: ClassVar[str]
    params: Any

    @property
    def n_states(self) -> int:
        """Number of plant states n: the length of x, of an initial state and of ``dx``."""

    def packed(self) -> np.ndarray:
        """The 1-D float64 parameter vector ``p`` of the ``rhs`` hook.

        Every run of a batch must give the same length (one row per run); only the plant's
        own compiled code reads it.
        """

    def dynamics(self, t, x, u, fd=0.0) -> np.ndarray:
        """x' = f(t, x, u, F_d) in numpy: the same arithmetic as the compiled ``rhs`` hook.

        Parameters
        ----------
        t : float
            Time (s).
        x : array (..., n)
            States, with any leading batch axes.
        u, fd : float or array (...)
            The input (in ``input_unit``) and the disturbance, a generalised force on the
            unactuated coordinate; both broadcast against the batch axes of x.

        Returns
        -------
        ndarray (..., n)
        """

    def mass_matrix(self, x) -> np.ndarray:
        """M(q) of ``M(q) q'' + h(q, q') = B u + E F_d`` at states x (..., n): shape (..., k, k),
        k configuration coordinates."""

    def bias(self, x) -> np.ndarray:
        """h(q, q') (centrifugal, Coriolis, gravity and damping terms) at states x: (..., k)."""

    def input_matrix(self, x) -> np.ndarray:
        """B(q), how u enters the k configuration equations, at states x: shape (..., k)."""

    def energy(self, x) -> np.ndarray:
        """Total energy ``q'^T M q' / 2 + V(q)`` (J for SI parameters) at states x: shape (...)."""

    def normal_form(self) -> NormalForm:
        """The normal form z = T(x) of eq. (7) built from these parameters.

        A controller calls it on its *nominal* plant; the kernel then evaluates it on the
        true plant's state.
        """

    def to_dict(self) -> dict:
        """JSON-ready configuration with a ``"kind"`` key, saved with every run.

        ``from_dict(d)`` of the class registered for that kind
        (:func:`~underact.registry.register_kind`) must rebuild the plant from it.
        """


@runtime_checkable
class NormalForm(Protocol):
    """The change of coordinates z = T(x) of eq. (7), built from a (nominal) plant.

    ``n`` is the length of z; the kernel calls ``hooks['in_domain'](x, p)`` and then
    ``hooks['to_normal'](x, p, z)`` (``p = packed()``) before every evaluation of the law.
    """

    hooks: ClassVar[Hooks]
    n: int

    def packed(self) -> np.ndarray:
        """The 1-D float64 parameter vector ``p`` of the ``in_domain`` and ``to_normal`` hooks;
        the same length for every run of a batch."""

    def to_normal(self, x) -> np.ndarray:
        """z = T(x) of eq. (7): states (..., n_x) to normal coordinates (..., n).

        Must agree with the compiled ``to_normal`` hook, and raise
        :class:`~underact.errors.NormalFormError` outside the domain (a controller's Python
        ``control()`` relies on it).
        """

    def from_normal(self, z) -> np.ndarray:
        """x = T^{-1}(z), the inverse of :meth:`to_normal`: (..., n) to (..., n_x)."""

    def in_domain(self, x) -> np.ndarray:
        """Where T is defined: a boolean array (...) for states x (..., n_x); never raises.

        Must agree with the compiled ``in_domain`` hook, whose first False stops a run
        (``STATUS_DOMAIN``); ``simulate`` refuses an initial state outside.
        """

    def check_domain(self, x, what: str = "x") -> np.ndarray:
        """x as a float64 array, or a NormalFormError naming ``what`` if a state is outside the
        domain (``simulate`` calls it to explain a refused initial state)."""

    def domain_description(self) -> str:
        """A short sentence, the ``divergence_reason`` of a run that left the domain."""


@runtime_checkable
class Controller(Protocol):
    """A controller with its own continuous state w (e.g. the adaptive weights Theta_hat).

    The kernel calls ``hooks['law'](t, x, z, w, p, dw, scratch)`` (``p = packed()``, w and dw
    of length ``n_states``, ``scratch`` of ``scratch_size()`` entries) for u and w', and
    ``hooks['check'](w, p)`` after every accepted step. ``simulate`` also calls
    ``final_metrics(w)`` (extra columns from the final w) and saves
    ``nominal_plant.to_dict()``; :class:`~underact.controllers.base.ControllerBase` provides
    both.
    """

    hooks: ClassVar[Hooks]
    name: str
    normal_form: NormalForm

    @property
    def n_states(self) -> int:
        """Size of the controller's state w, integrated with the plant's (0 for a static law);
        the same for every run of a batch."""

    def initial_state(self) -> np.ndarray:
        """w(0), shape (n_states,)."""

    def packed(self) -> np.ndarray:
        """The 1-D float64 parameter vector ``p`` of the ``law`` and ``check`` hooks; the same
        length for every run of a batch."""

    def scratch_size(self) -> int:
        """Number of float64 work entries the ``law`` hook gets as ``scratch`` (z comes
        separately); the same for every run of a batch."""

    def check_reasons(self) -> dict:
        """``{code: message}`` for the status codes (>= ``STATUS_CONTROLLER`` = 16) that the
        ``check`` hook may return: the ``divergence_reason`` of a run it stops."""

    def to_dict(self) -> dict:
        """JSON-ready configuration with a ``"kind"`` key, saved with every run.

        ``from_dict(d, nominal)`` of the class registered for that kind
        (:func:`~underact.registry.register_kind`) must rebuild the controller from it on the
        nominal plant.
        """


@runtime_checkable
class Element(Protocol):
    """A loop element between the controller's output and the plant's input.

    Its ``n_continuous`` states c start at 0 and are integrated with the plant (``apply``
    writes c' into dc); its ``n_discrete`` states d change only in ``sample``, at the step
    boundaries.
    """

    hooks: ClassVar[Hooks]
    n_continuous: int
    n_discrete: int

    def packed(self, *, dt: float) -> np.ndarray:
        """The 1-D float64 parameter vector ``p`` of the ``sample`` and ``apply`` hooks, given
        the integration step ``dt`` (s) (e.g. a hold's period as a number of steps)."""

    def initial_discrete(self) -> np.ndarray:
        """d(0), shape (n_discrete,) (empty for an element without discrete state)."""

    def to_dict(self) -> dict:
        """JSON-ready configuration with a ``"kind"`` key, rebuilt by ``from_dict(d)`` of the
        class registered for that kind."""


@runtime_checkable
class Sensor(Protocol):
    """What the controller sees instead of the true state: sampled, quantized or noisy
    readings and estimated velocities (e.g. :class:`~underact.sensors.lab.LabSensors`).

    Its discrete state d starts with the measured state (the plant's ``n_states`` values,
    which the controller and its normal form read); ``measure`` updates it at the step
    boundaries (``steps_per_sample`` steps apart) from the true state.
    """

    hooks: ClassVar[Hooks]

    def steps_per_sample(self, dt: float) -> int:
        """The sampling period in integration steps of ``dt`` (a ConfigError unless whole)."""

    def packed(self, *, dt: float, n_states: int) -> np.ndarray:
        """The 1-D float64 parameter vector ``p`` of ``measure`` at the step ``dt``, for a
        plant of ``n_states`` states (a ConfigError for a plant it cannot read)."""

    def initial_discrete(self, *, n_states: int) -> np.ndarray:
        """d(0): at least ``n_states`` values, the measured state first."""

    def to_dict(self) -> dict:
        """JSON-ready configuration with a ``"kind"`` key, rebuilt by ``from_dict(d)`` of the
        class registered for that kind."""


@runtime_checkable
class Disturbance(Protocol):
    """A generalised force on the unactuated coordinate, F_d(t)."""

    hooks: ClassVar[Hooks]

    def packed(self) -> np.ndarray:
        """The 1-D float64 parameter vector ``p`` of the ``force(t, p)`` hook."""

    def __call__(self, t) -> np.ndarray:
        """F_d(t) in numpy at times t (s): the values of the compiled ``force`` hook."""

    def to_dict(self) -> dict:
        """JSON-ready configuration with a ``"kind"`` key, rebuilt by ``from_dict(d)`` of the
        class registered for that kind."""


@runtime_checkable
class Observer(Protocol):
    """A streaming metric: compiled accumulators with a declared layout.

    ``ctx`` is an :class:`~underact.observers.standard.ObserverContext` (the step ``dt`` and
    the horizon ``t_final`` in s, the plant's state names and position indices). An observer
    also gives ``to_dict()``, saved with every run.
    """

    hooks: ClassVar[Hooks]

    def n_acc(self, ctx) -> int:
        """Number of accumulator entries; must equal ``len(initial(ctx))``."""

    def packed(self, ctx) -> np.ndarray:
        """The 1-D float64 parameter vector ``p`` of the ``start`` and ``update`` hooks."""

    def initial(self, ctx) -> np.ndarray:
        """The accumulators before ``start``, shape (n_acc(ctx),)."""

    def columns(self, acc: np.ndarray, run) -> dict:
        """The row's columns from the final accumulators ``acc`` and how the run ended.

        ``run`` is a :class:`~underact.simulation.simulate.RunInfo`. A quantity the run did
        not measure is NaN, never 0.
        """
