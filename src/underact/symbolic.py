"""Bring your own system: a two-degree-of-freedom plant with one input, from its Lagrangian
in SymPy or from its matrices M(q), h(q, q'), B(q), compiled into a plant like the built-in
ones (it runs in :func:`underact.simulate`, the gain design, every controller and the
Monte Carlo commands).

From ``T`` (kinetic energy, quadratic in the velocities) and ``V`` the reduced dynamics of
eq. (4-5) are formed by Euler-Lagrange: ``M = d^2 T/dq'^2`` and
``h = (d(M q')/dq) q' - dT/dq + dV/dq``, so that ``M q'' + h = B u + E F_d`` with the input
on the actuated coordinate (``B = e_a``, or the given B(q)) and the disturbance on the
unactuated one. Solving the 2x2 system gives the accelerations; SymPy writes them as
Python source (numpy functions, which numba compiles for scalars) into a module file of the
kernel cache, named by a digest of the expressions, so a second process imports it instead
of repeating the SymPy work, and the kernels built on it are cached like any other.

The normal form follows the case of the system (two classes of Olfati-Saber's):

- **M depends on q_u only** (the unactuated coordinate is the shape variable; rotary
  pendulum, cart-pole): ``z1 = q_a + int_0^{q_u} m_uu/m_au ds``, ``z2 = q_a' + (m_uu/m_au)
  q_u'``, ``z3 = q_u``, ``z4 = q_u'`` (eq. 7), valid where m_au != 0. The integral is SymPy's
  closed form when it has one that evaluates to the quadrature; otherwise it is tabulated
  once by quadrature and interpolated (cubic Hermite with the exact derivative m_uu/m_au).
- **M constant** (the actuated coordinate is the shape variable; inertia-wheel pendulum):
  the flat output ``z1 = q_u + (m_au/m_uu) q_a``, ``z2`` its rate, ``z3 = -V'(q_u)/m_uu``,
  ``z4 = -V''(q_u) q_u'/m_uu``, valid where ``-V''`` keeps its sign at upright.

Either way, where ``d z2'/d z3 < 0`` at the origin the chain is flipped (``z3, z4`` change
sign), and the input gain ``phi_n`` must not vanish on the domain. A system in neither
case, or one whose condition fails, gets a :class:`~underact.errors.ConfigError` that
names the condition and where it fails.
"""

from __future__ import annotations

import hashlib
import importlib.util
import math
import os
import sys
import tempfile
from dataclasses import dataclass, field, make_dataclass

import numpy as np

from .errors import ConfigError
from .normal_forms.base import AngleDomain
from .parts import Hooks, check_real
from .plants.base import fields_dict, perturbed_copy

__all__ = ["System", "system_from_lagrangian", "system_from_matrices",
           "TabulatedIntegral", "GENERATOR_VERSION"]

GENERATOR_VERSION = "3"  # 3: the class conditions of _check_class
_TABLE_POINTS = 2001  # knots of a tabulated z1 integral over the domain


def _sympy():
    try:
        import sympy
    except ImportError as exc:  # pragma: no cover - sympy is the "symbolic" extra
        raise ConfigError("underact.symbolic needs SymPy (pip install 'underact[symbolic]')"
                          ) from exc
    return sympy


# --- symbolic derivation ---------------------------------------------------------------------
def _reduced_dynamics(T, V, q, qd):
    """(M, h) of ``M q'' + h = tau`` from T and V by Euler-Lagrange."""
    sp = _sympy()
    qd_vec = sp.Matrix(qd)
    M = sp.hessian(T, qd).applyfunc(sp.expand)
    Mqd = M * qd_vec
    h = (Mqd.jacobian(q) * qd_vec - sp.Matrix([sp.diff(T, qi) for qi in q])
         + sp.Matrix([sp.diff(V, qi) for qi in q]))
    return M, h.applyfunc(sp.expand)


def _check_quadratic(T, qd):
    sp = _sympy()
    for v in qd:
        if sp.simplify(sp.diff(T, v, 3)) != 0:
            raise ConfigError(f"T: the kinetic energy must be quadratic in the velocities; it "
                              f"has a term of degree 3 or more in {v}")
    lin = [sp.simplify(T.subs({v: 0 for v in qd}))] + [
        sp.simplify(sp.diff(T, v).subs({w: 0 for w in qd})) for v in qd]
    if any(e != 0 for e in lin):
        raise ConfigError("T: the kinetic energy must be a quadratic form in the velocities "
                          "(no constant or linear terms)")


# --- code generation -----------------------------------------------------------------------
def _printer():
    from sympy.printing.numpy import NumPyPrinter

    return NumPyPrinter({"fully_qualified_modules": True, "allow_unknown_functions": False})


def _function_source(name, args, exprs) -> str:
    """``def name(args): ... return (exprs)`` with common subexpressions shared."""
    sp = _sympy()
    pr = _printer()
    subs, reduced = sp.cse(list(exprs), symbols=sp.numbered_symbols("_c"))
    lines = [f"def {name}({', '.join(str(a) for a in args)}):"]
    for s, e in subs:
        lines.append(f"    {s} = {pr.doprint(e)}")
    outs = [pr.doprint(e) for e in reduced]
    if len(outs) == 1:
        lines.append(f"    return {outs[0]} + 0.0 * {args[0]}" if reduced[0].is_number
                     else f"    return {outs[0]}")
    else:
        lines.append(f"    return ({', '.join(outs)},)")
    return "\n".join(lines) + "\n"


def _module_source(exprs: dict, nparams: int, has_f: bool) -> str:
    """The generated module: numpy-level functions and the compiled ``rhs`` and normal-form
    hooks (their packed layouts documented in :class:`System`)."""
    pargs = ", ".join(f"p[{i}]" for i in range(nparams))
    npargs = ", ".join(f"p[{2 + i}]" for i in range(nparams))
    src = ["# generated by underact.symbolic (version " + GENERATOR_VERSION + "); do not edit",
           "import numpy", "from underact.parts import hook", ""]
    src += exprs.values()
    src += ["accelerations_nb = hook(accelerations)", "nf_ratio_nb = hook(nf_ratio)",
            "nf_z3_nb = hook(nf_z3)", "nf_z4c_nb = hook(nf_z4c)"]
    if has_f:
        src += ["nf_integral_nb = hook(nf_integral)"]
    src += ["", "", "@hook", "def rhs(t, x, u, fd, p, dx):",
            f"    a, b = accelerations_nb(x[0], x[1], x[2], x[3], u, fd, {pargs})",
            "    dx[0] = x[1]", "    dx[1] = a", "    dx[2] = x[3]", "    dx[3] = b", ""]
    # normal form layout: [limit, sign, plant params (nparams), table n, q0, step, values...,
    # slopes...]; shape variable (case A) or flat output (case B) chosen by the module's kind
    src += ["", "@hook", "def nf_in_domain(x, p):", "    return abs(x[2]) < p[0]", ""]
    src += ["", "@hook", "def nf_table(q, p):",
            f"    o = {2 + nparams}",
            "    n = int(p[o])",
            "    q0 = p[o + 1]",
            "    h = p[o + 2]",
            "    s = (q - q0) / h",
            "    i = int(s)",
            "    if i < 0:",
            "        i = 0",
            "    elif i > n - 2:",
            "        i = n - 2",
            "    t = s - i",
            "    y0 = p[o + 3 + i]",
            "    y1 = p[o + 4 + i]",
            "    d0 = p[o + 3 + n + i] * h",
            "    d1 = p[o + 4 + n + i] * h",
            "    t2 = t * t",
            "    t3 = t2 * t",
            "    return ((2.0 * t3 - 3.0 * t2 + 1.0) * y0 + (t3 - 2.0 * t2 + t) * d0"
            " + (-2.0 * t3 + 3.0 * t2) * y1 + (t3 - t2) * d1)", ""]
    integral = (f"nf_integral_nb(q, {npargs})" if has_f else "nf_table(q, p)")
    src += ["", "@hook", "def nf_to_normal_shape(x, p, z):",
            "    q = x[2]",
            f"    z[0] = x[0] + {integral}",
            f"    z[1] = x[1] + nf_ratio_nb(q, {npargs}) * x[3]",
            "    z[2] = p[1] * q",
            "    z[3] = p[1] * x[3]", ""]
    src += ["", "@hook", "def nf_to_normal_flat(x, p, z):",
            "    q = x[2]",
            f"    r = nf_ratio_nb(q, {npargs})",
            "    z[0] = q + r * x[0]",
            "    z[1] = x[3] + r * x[1]",
            f"    z[2] = p[1] * nf_z3_nb(q, {npargs})",
            f"    z[3] = p[1] * nf_z4c_nb(q, {npargs}) * x[3]", ""]
    return "\n".join(src) + "\n"


def _load_module(src: str):
    from .simulation.cache import cache_dir

    key = hashlib.sha256(src.encode()).hexdigest()[:24]
    mod_name = f"underact_system_{key}"
    d = cache_dir()
    path = d / f"sys_{key}.py"
    if not path.exists() or path.read_text() != src:  # (also when the cache dir changed)
        fd, tmp = tempfile.mkstemp(dir=d, suffix=".py.tmp")
        with os.fdopen(fd, "w") as fh:
            fh.write(src)
        os.replace(tmp, path)
    if mod_name in sys.modules:
        return sys.modules[mod_name]
    spec = importlib.util.spec_from_file_location(mod_name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[mod_name] = mod
    spec.loader.exec_module(mod)
    return mod


# --- the tabulated integral ---------------------------------------------------------------
@dataclass(frozen=True)
class TabulatedIntegral:
    """``F(q) = int_0^q f(s) ds`` on [-limit, limit]: knots, values and exact slopes."""

    q0: float
    step: float
    values: np.ndarray
    slopes: np.ndarray

    @classmethod
    def build(cls, f, limit: float, n: int = _TABLE_POINTS) -> TabulatedIntegral:
        """Tabulate by composite Gauss-Legendre (8 points per interval) from 0 outwards."""
        q = np.linspace(-limit, limit, n)
        h = q[1] - q[0]
        xg, wg = np.polynomial.legendre.leggauss(8)
        mid = 0.5 * (q[:-1] + q[1:])
        pts = mid[:, None] + 0.5 * h * xg[None, :]
        pieces = 0.5 * h * (np.asarray(f(pts), float) * wg[None, :]).sum(axis=1)
        F = np.concatenate([[0.0], np.cumsum(pieces)])
        F -= np.interp(0.0, q, F) if n % 2 == 0 else F[n // 2]  # F(0) = 0 (odd n: a knot)
        return cls(float(q[0]), float(h), F, np.asarray(f(q), float))

    def packed(self) -> np.ndarray:
        """[n, q0, step, values (n), slopes (n)] for the compiled hook."""
        n = len(self.values)
        return np.concatenate([[n, self.q0, self.step], self.values, self.slopes])

    def __call__(self, q) -> np.ndarray:
        """Cubic Hermite interpolation (numpy), the same arithmetic as the hook."""
        q = np.asarray(q, float)
        n, h = len(self.values), self.step
        s = (q - self.q0) / h
        i = np.clip(np.floor(s).astype(int), 0, n - 2)
        t = s - i
        t2, t3 = t * t, t * t * t
        return ((2 * t3 - 3 * t2 + 1) * self.values[i] + (t3 - 2 * t2 + t) * self.slopes[i] * h
                + (-2 * t3 + 3 * t2) * self.values[i + 1] + (t3 - t2) * self.slopes[i + 1] * h)


# --- the system ------------------------------------------------------------------------------
@dataclass
class System:
    """A user's system, derived and compiled: make parameters with :meth:`params`, a plant
    with :meth:`plant`, and register it by name with :meth:`register`.

    ``case`` is ``"shape-variable"`` (M depends on q_u) or ``"flat-output"`` (M constant);
    ``z1_form`` says how z1 is computed there (``"closed"``, ``"table"`` or ``"flat"``).
    """

    name: str
    param_names: tuple
    defaults: dict
    case: str
    module: object
    state_names: tuple
    state_units: tuple
    input_unit: str
    uncertain_fields: tuple
    lqr_x_max: tuple
    disturbance_scale: float | None
    u_rated: float | None
    closed_integral: bool
    sources: dict = field(default_factory=dict)

    def __post_init__(self):
        cls_fields = [(n, float) for n in self.param_names]
        cls_fields += [("name", str, field(default=self.name)),
                       ("u_rated", object, field(default=self.u_rated)),
                       ("disturbance_scale", object, field(default=self.disturbance_scale))]
        system = self

        def _post(p):
            for n in system.param_names:
                check_real("", n, getattr(p, n))

        def perturbed(p, **factors):
            return perturbed_copy(p, factors, system.param_names)

        def as_array(p):
            return np.array([getattr(p, n) for n in system.param_names], dtype=np.float64)

        m = self.module
        to_normal = m.nf_to_normal_shape if self.case == "shape-variable" \
            else m.nf_to_normal_flat
        self.nf_class = type(f"{_identifier(self.name)}NormalForm", (GeneratedNormalForm,),
                             {"hooks": Hooks("normal form", {"in_domain": m.nf_in_domain,
                                              "to_normal": to_normal})})
        self.params_class = make_dataclass(
            f"{_identifier(self.name)}Params", cls_fields, frozen=True,
            namespace={"__post_init__": _post, "perturbed": perturbed, "as_array": as_array,
                       "to_dict": fields_dict, "system": self})
        self.plant_class = _plant_class(self)
        from .registry import register_kind, register_params_type

        register_params_type(self.params_class, self.plant_class)
        register_kind(self.plant_class, replace=True)

    @property
    def a_over_cos(self) -> bool:
        """Whether m_uu/m_au = a / cos(q_u) exactly (the rotary pendulum's and the cart-pole's
        form): then the plant uses the library's own shape-variable normal form."""
        return hasattr(self.module, "nf_a")

    def params(self, **values):
        """Parameters: the defaults given to the system, overridden by ``values``."""
        vals = {**self.defaults, **values}
        missing = [n for n in self.param_names if n not in vals]
        if missing:
            raise ConfigError(f"{missing[0]}: no value given for this parameter")
        unknown = [k for k in vals if k not in self.param_names]
        if unknown:
            raise ConfigError(f"{unknown[0]}: not a parameter of {self.name} (its parameters: "
                              f"{', '.join(self.param_names)})")
        return self.params_class(**vals)

    def plant(self, **values):
        """The plant on :meth:`params`."""
        return self.plant_class(self.params(**values))

    def register(self, name: str, *, scenarios, tuned_poles, tuned_gamma: float,
                 rbf_input_scale, description: str = "", reproduce_scenarios=None,
                 source: str = "", **entry_fields):
        """Register the system as a named plant (``--plant name`` on the command line)."""
        from .registry import PlantEntry, register_plant

        sc = {s.name: s for s in scenarios}
        system = self

        def make(damping=False):
            if damping:
                raise ConfigError(f"damping: the system {system.name} has no damping option; "
                                  f"write the damping into h or T, V yourself")
            return system.params()

        return register_plant(PlantEntry(
            name=name, description=description or f"user system {self.name}",
            plant_class=self.plant_class, make=make, scenarios=sc,
            reproduce_scenarios=tuple(reproduce_scenarios or sc), tuned_poles=tuple(tuned_poles),
            tuned_gamma=float(tuned_gamma), rbf_input_scale=tuple(rbf_input_scale),
            source=source, **entry_fields), replace=True)


def _identifier(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name.title()) or "System"


def _plant_class(system: System):
    from .plants.base import ManipulatorPlant

    mod = system.module
    sname = system.state_names

    class SymbolicPlant(ManipulatorPlant):
        """A plant compiled from a user's system (:mod:`underact.symbolic`)."""

        hooks = Hooks("plant", {"rhs": mod.rhs})
        kind = f"system:{system.name}"
        params_class = system.params_class
        uncertain_fields = system.uncertain_fields
        state_names = sname
        state_units = system.state_units
        angle_name = sname[2]
        input_unit = system.input_unit
        disturbance_name = "F_d"
        lqr_x_max = system.lqr_x_max
        sys = system

        def _p(self):
            return self.params.as_array()

        def mass_matrix(self, x):
            """M(q), shape (..., 2, 2)."""
            x = self._check_x(x)
            maa, mau, muu = (np.broadcast_to(np.asarray(v, float), x.shape[:-1])
                             for v in mod.mass(x[..., 0], x[..., 2], *self._p()))
            return np.stack([np.stack([maa, mau], -1), np.stack([mau, muu], -1)], -2)

        def bias(self, x):
            """h(q, q'), shape (..., 2)."""
            x = self._check_x(x)
            ha, hu = (np.broadcast_to(np.asarray(v, float), x.shape[:-1])
                      for v in mod.bias(x[..., 0], x[..., 1], x[..., 2], x[..., 3], *self._p()))
            return np.stack([ha, hu], -1)

        def potential(self, x):
            """V(q)."""
            x = self._check_x(x)
            return np.broadcast_to(np.asarray(mod.potential(x[..., 0], x[..., 2], *self._p()),
                                              float), x.shape[:-1])

        def input_matrix(self, x):
            """B(q), shape (..., 2)."""
            x = self._check_x(x)
            ba, bu = (np.broadcast_to(np.asarray(v, float), x.shape[:-1])
                      for v in mod.input_vector(x[..., 0], x[..., 2], *self._p()))
            return np.stack([ba, bu], -1)

        def accelerations(self, x, u, fd):
            """(q_a'', q_u''): the arithmetic the compiled hook is built from."""
            return mod.accelerations(x[..., 0], x[..., 1], x[..., 2], x[..., 3], u, fd,
                                     *self._p())

        def normal_form(self):
            """The normal form of the system's case, on these (nominal) parameters: the
            library's own :class:`ShapeVariableNormalForm` where m_uu/m_au = a / cos(q_u)
            (so the estimator of a and a_factor work), else the generated one."""
            return GeneratedNormalForm.build(system, self.params)

        @classmethod
        def from_dict(cls, d: dict, nominal=None):
            d = {k: v for k, v in d.items() if k != "kind"}
            try:
                return cls(cls.params_class(**d))
            except TypeError as exc:
                raise ConfigError(f"plant: {exc}") from None

    SymbolicPlant.__name__ = SymbolicPlant.__qualname__ = f"{_identifier(system.name)}Plant"
    return SymbolicPlant


# --- the normal form of a user's system ----------------------------------------------------
@dataclass(frozen=True, eq=False)
class GeneratedNormalForm(AngleDomain):
    """The normal form of a :class:`System` on given parameters (its case decides the map)."""

    system: System
    values: np.ndarray  # the plant parameters, as the generated functions take them
    limit: float  # |q_u| < limit: the domain
    sign: float  # +1, or -1 where the chain had to be flipped
    table: TabulatedIntegral | None
    n = 4
    actuated = 0
    unactuated = 2

    hooks = None  # set on the system's own subclass (System.nf_class)

    @property
    def angle_name(self) -> str:
        return self.system.state_names[2]

    @classmethod
    def build(cls, system: System, params):
        """The normal form on ``params``: the library's :class:`ShapeVariableNormalForm`
        where m_uu/m_au = a / cos(q_u) (its domain is then |q_u| < pi/2), else the generated
        map, its domain found and its conditions checked."""
        vals = params.as_array()
        m = system.module
        plant = system.plant_class(params)
        if system.a_over_cos:
            from .normal_forms.shape_variable import ShapeVariableNormalForm

            a = float(m.nf_a(*vals)) if len(vals) else float(m.nf_a(0.0))
            if not (math.isfinite(a) and a > 0):
                raise ConfigError(f"{system.name}: m_uu/m_au = a / cos(q_u) with a = {a!r}; the "
                                  f"normal form needs a > 0 (flip the sign of q_a or q_u)")
            nf = ShapeVariableNormalForm(a=a, actuated=0, unactuated=2,
                                         angle_name=system.state_names[2])
            _check_input_gain(system, plant, nf)
            return nf
        if system.case == "shape-variable":
            limit = _domain(lambda q: m.nf_mau(q, *vals), "m_au", "the inertia coupling "
                            "m_au(q_u), whose ratio m_uu/m_au defines z1 (eq. 7)")
        else:
            limit = _domain(lambda q: m.nf_z4c(q, *vals), "-V''(q_u)/m_uu",
                            "the gravity stiffness -V''(q_u), by which z3 = -V'(q_u)/m_uu is "
                            "invertible")
        table = None
        if system.case == "shape-variable" and not system.closed_integral:
            table = TabulatedIntegral.build(lambda q: m.nf_ratio(q, *vals), limit)
        cls = system.nf_class
        nf = cls(system, vals, limit, 1.0, table)
        # the sign of d z2'/d z3 at the origin: flip z3, z4 if it is negative
        eps = 1e-6
        x = np.zeros(4)
        x[2] = eps
        d = (nf.normal_derivative(x, plant.dynamics(0.0, x, 0.0))[1]
             - nf.normal_derivative(-x, plant.dynamics(0.0, -x, 0.0))[1]) / (2 * nf.to_normal(x)[2])
        if not (math.isfinite(d) and d != 0.0):
            raise ConfigError(f"{system.name}: d z2'/d z3 = {d!r} at the origin: gravity does "
                              f"not act on the chain there, so the system is not of the class")
        if d < 0:
            nf = cls(system, vals, limit, -1.0, table)
        _check_input_gain(system, plant, nf)
        return nf

    def packed(self) -> np.ndarray:
        """[limit, sign, plant parameters, table (n, q0, step, values, slopes) or n = 0]."""
        tab = self.table.packed() if self.table is not None else np.zeros(3)
        return np.concatenate([[self.limit, self.sign], self.values, tab])

    def to_dict(self) -> dict:
        """``kind`` and what defines the map."""
        return {"kind": f"generated-{self.system.case}", "system": self.system.name,
                "limit": self.limit, "sign": self.sign,
                "z1": "tabulated" if self.table is not None else "closed form"}

    def z_units(self, state_units) -> tuple:
        """Units of z: the state's for the shape variable; for the flat output z1, z2 those
        of q_u, q_u', and z3, z4 the acceleration they are."""
        if self.system.case == "shape-variable" or not state_units:
            return tuple(state_units)
        return (state_units[2], state_units[3], f"{state_units[3]}/s", f"{state_units[3]}/s²")

    @property
    def domain_limit(self) -> float:
        """|q_u| < domain_limit: the domain (the :class:`AngleDomain` checks use it)."""
        return self.limit

    def _integral(self, q):
        m = self.system.module
        if self.table is not None:
            return self.table(q)
        return np.asarray(m.nf_integral(q, *self.values), float)

    def to_normal(self, x) -> np.ndarray:
        """z = T(x); x has shape (..., 4)."""
        x = self.check_domain(x)
        m, v, s = self.system.module, self.values, self.sign
        q, qd = x[..., 2], x[..., 3]
        r = np.asarray(m.nf_ratio(q, *v), float)
        if self.system.case == "shape-variable":
            return np.stack([x[..., 0] + self._integral(q), x[..., 1] + r * qd, s * q, s * qd],
                            axis=-1)
        return np.stack([q + r * x[..., 0], qd + r * x[..., 1],
                         s * np.asarray(m.nf_z3(q, *v), float),
                         s * np.asarray(m.nf_z4c(q, *v), float) * qd], axis=-1)

    def from_normal(self, z) -> np.ndarray:
        """x = T^{-1}(z) (Newton on z3 for the flat output)."""
        z = np.asarray(z, dtype=np.float64)
        m, v, s = self.system.module, self.values, self.sign
        x = np.empty(z.shape)
        if self.system.case == "shape-variable":
            q, qd = s * z[..., 2], s * z[..., 3]
            x[..., 0] = z[..., 0] - self._integral(q)
            x[..., 1] = z[..., 1] - np.asarray(m.nf_ratio(q, *v), float) * qd
        else:
            target = s * z[..., 2]
            q = np.zeros(z.shape[:-1])
            for _ in range(60):  # z3(q) is monotone on the domain; its slope is z4c
                f = np.asarray(m.nf_z3(q, *v), float) - target
                q = np.clip(q - f / np.asarray(m.nf_z4c(q, *v), float), -self.limit, self.limit)
            qd = s * z[..., 3] / np.asarray(m.nf_z4c(q, *v), float)
            r = np.asarray(m.nf_ratio(q, *v), float)
            x[..., 0] = (z[..., 0] - q) / r
            x[..., 1] = (z[..., 1] - qd) / r
        x[..., 2], x[..., 3] = q, qd
        return x

    def normal_derivative(self, x, xdot) -> np.ndarray:
        """z' = (dT/dx) x' (eq. 8), given x and x'."""
        x = np.asarray(x, float)
        xdot = np.asarray(xdot, float)
        m, v, s = self.system.module, self.values, self.sign
        q, qd = x[..., 2], x[..., 3]
        r = np.asarray(m.nf_ratio(q, *v), float)
        dr = np.asarray(m.nf_dratio(q, *v), float)
        if self.system.case == "shape-variable":
            return np.stack([xdot[..., 0] + r * xdot[..., 2],
                             xdot[..., 1] + r * xdot[..., 3] + dr * qd * xdot[..., 2],
                             s * xdot[..., 2], s * xdot[..., 3]], axis=-1)
        c = np.asarray(m.nf_z4c(q, *v), float)
        dc = np.asarray(m.nf_dz4c(q, *v), float)
        return np.stack([xdot[..., 2] + r * xdot[..., 0], xdot[..., 3] + r * xdot[..., 1],
                         s * c * xdot[..., 2],
                         s * (c * xdot[..., 3] + dc * qd * xdot[..., 2])], axis=-1)


def _check_input_gain(system, plant, nf) -> None:
    """phi_n = d z4'/du of one sign on the domain (Assumption 2), or an error naming where."""
    from .normal_forms.shape_variable import input_gain

    limit = nf.domain_limit
    grid = np.zeros((201, 4))
    grid[:, 2] = np.linspace(-0.98 * limit, 0.98 * limit, 201)
    g = np.asarray(input_gain(plant, nf, grid), float)
    if not (np.all(g > 0) or np.all(g < 0)):
        k = int(np.argmin(np.abs(g)))
        raise ConfigError(f"{system.name}: the input gain phi_n = d z4'/du vanishes or changes "
                          f"sign on the domain |{nf.angle_name}| < {limit:.4g} (near "
                          f"{nf.angle_name} = {grid[k, 2]:.4g}, phi_n = {g[k]:.3g}); "
                          f"Assumption 2 fails there")


def _domain(f, what: str, meaning: str) -> float:
    """The largest L <= pi with f != 0 of one sign on |q| < L (bisected to 1e-12)."""
    f0 = float(f(0.0))
    if not (math.isfinite(f0) and f0 != 0.0):
        raise ConfigError(f"{what} = {f0!r} at upright (q_u = 0): {meaning} must not vanish "
                          f"there")
    q = np.linspace(0.0, math.pi, 3142)
    ends = []
    for sgn in (1.0, -1.0):
        vals = np.asarray(f(sgn * q), float) * np.sign(f0)
        bad = np.flatnonzero(~(vals > 0))
        if bad.size == 0:
            ends.append(math.pi)
            continue
        lo, hi = q[bad[0] - 1], q[bad[0]]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if float(f(sgn * mid)) * np.sign(f0) > 0:
                lo = mid
            else:
                hi = mid
        ends.append(lo)
    return float(min(ends))


# --- entry points ------------------------------------------------------------------------------
def system_from_lagrangian(T, V, q, qd, *, actuated, params: dict, name: str = "system",
                           input_vector=None, state_units=("rad", "rad/s", "rad", "rad/s"),
                           input_unit: str = "N·m", uncertain=None, lqr_x_max=None,
                           disturbance_scale: float | None = None,
                           u_rated: float | None = None) -> System:
    """A :class:`System` from kinetic energy ``T`` and potential ``V`` (SymPy expressions).

    ``q``, ``qd``: the two coordinates and their velocities (SymPy symbols); ``actuated``:
    the actuated coordinate (one of ``q``), the other being unactuated with 0 at upright.
    ``params``: the other symbols with their default values (SI units). ``input_vector``:
    B(q) as two expressions in (q_a, q_u) order (default: the input on q_a alone).
    ``uncertain``: the parameters a Monte Carlo study perturbs (default: all).
    ``lqr_x_max``: the LQR baseline's Bryson maxima of the state (default: 1 for every
    state). ``disturbance_scale``: the scale of ``disturbance_rel`` scenarios (N·m).
    """
    sp = _sympy()
    q, qd = list(q), list(qd)
    if len(q) != 2 or len(qd) != 2:
        raise ConfigError("q, qd: give two coordinates and their two velocities")
    if actuated not in q:
        raise ConfigError(f"actuated: must be one of q = {q}, got {actuated!r}")
    order = [0, 1] if q[0] == actuated else [1, 0]
    q, qd = [q[i] for i in order], [qd[i] for i in order]
    T, V = sp.sympify(T), sp.sympify(V)
    _check_quadratic(T, qd)
    M, h = _reduced_dynamics(T, V, q, qd)
    return _build(M, h, V, q, qd, params=params, name=name, input_vector=input_vector,
                  state_units=state_units, input_unit=input_unit, uncertain=uncertain,
                  lqr_x_max=lqr_x_max, disturbance_scale=disturbance_scale, u_rated=u_rated,
                  sources={"T": sp.srepr(T), "V": sp.srepr(V)}, potential_in_h=True)


def system_from_matrices(M, h, V, q, qd, *, actuated, params: dict, name: str = "system",
                         input_vector=None, state_units=("rad", "rad/s", "rad", "rad/s"),
                         input_unit: str = "N·m", uncertain=None, lqr_x_max=None,
                         disturbance_scale: float | None = None,
                         u_rated: float | None = None) -> System:
    """A :class:`System` from M(q) (2x2), h(q, q') (2) and V(q) in the order of ``q`` (the
    potential is needed by the flat-output case and for the energy); the other arguments as
    :func:`system_from_lagrangian`'s.

    Each of M, h, V and ``input_vector`` is a SymPy expression (nested lists for M and h) or
    a Python callable written with arithmetic SymPy understands (``sympy.sin``, operators):
    it is called once, ``M(q_1, q_2)``, ``h(q_1, q_2, q_1', q_2')``, ``V(q_1, q_2)``,
    ``input_vector(q_1, q_2)``, on the coordinate symbols, to give the expressions.
    """
    sp = _sympy()
    q, qd = list(q), list(qd)
    if len(q) != 2 or len(qd) != 2:
        raise ConfigError("q, qd: give two coordinates and their two velocities")

    def expr(f, what, *args):
        if not callable(f):
            return f
        try:
            return f(*args)
        except (TypeError, AttributeError) as exc:
            raise ConfigError(f"{what}: a callable must accept the coordinate symbols and use "
                              f"SymPy-compatible arithmetic (sympy.sin, not numpy.sin): "
                              f"{exc}") from None

    M = expr(M, "M", *q)
    h = expr(h, "h", *q, *qd)
    V = expr(V, "V", *q)
    input_vector = expr(input_vector, "input_vector", *q)
    if actuated not in q:
        raise ConfigError(f"actuated: must be one of q = {q}, got {actuated!r}")
    M, h = sp.Matrix(M), sp.Matrix(h)
    if M.shape != (2, 2) or h.shape != (2, 1):
        raise ConfigError(f"M, h: expected a 2x2 M and a 2-vector h, got {M.shape}, {h.shape}")
    if sp.simplify(M[0, 1] - M[1, 0]) != 0:
        raise ConfigError("M: must be symmetric (M[0, 1] == M[1, 0])")
    if q[0] != actuated:
        perm = sp.Matrix([[0, 1], [1, 0]])
        M, h, q, qd = perm * M * perm, perm * h, q[::-1], qd[::-1]
    return _build(M, h, sp.sympify(V), q, qd, params=params, name=name,
                  input_vector=input_vector, state_units=state_units, input_unit=input_unit,
                  uncertain=uncertain, lqr_x_max=lqr_x_max,
                  disturbance_scale=disturbance_scale, u_rated=u_rated,
                  sources={"M": sp.srepr(M), "h": sp.srepr(h)}, potential_in_h=False)


def _derivation_key(*parts) -> str:
    sp = _sympy()
    h = hashlib.sha256(f"underact.symbolic {GENERATOR_VERSION}".encode())
    for p in parts:
        h.update(b"\0" + (sp.srepr(p) if isinstance(p, sp.Basic) else repr(p)).encode())
    return h.hexdigest()[:24]


def _cached_derivation(key: str):
    """(module, case, closed) of an earlier process's derivation of the same inputs, or None."""
    import json

    from .simulation.cache import cache_dir

    meta = cache_dir() / f"sysmeta_{key}.json"
    try:
        d = json.loads(meta.read_text())
        src = (cache_dir() / d["module_file"]).read_text()
    except (OSError, ValueError, KeyError):
        return None
    return _load_module(src), d["case"], bool(d["closed"])


def _store_derivation(key: str, mod, case: str, closed: bool) -> None:
    import json

    from .simulation.cache import cache_dir

    meta = cache_dir() / f"sysmeta_{key}.json"
    fd, tmp = tempfile.mkstemp(dir=cache_dir(), suffix=".json.tmp")
    with os.fdopen(fd, "w") as fh:
        json.dump({"module_file": os.path.basename(mod.__file__), "case": case,
                   "closed": closed}, fh)
    os.replace(tmp, meta)


def _build(M, h, V, q, qd, *, params, name, input_vector, state_units, input_unit, uncertain,
           lqr_x_max, disturbance_scale, u_rated, sources, potential_in_h) -> System:
    sp = _sympy()
    params = dict(params)
    psyms = list(params)
    key = _derivation_key(M, h, V, *q, *qd, sp.Matrix(input_vector or [1, 0]), *psyms,
                          potential_in_h)
    hit = _cached_derivation(key)
    if hit is not None:
        mod, case, closed = hit
        _check_class(M, h, V, q, qd, case, potential_in_h)  # cheap; never skipped by a cache
        for s_, v in params.items():
            check_real("params ", str(s_), v)
    else:
        mod, case, closed = _derive(M, h, V, q, qd, params, input_vector, potential_in_h)
        _store_derivation(key, mod, case, closed)
    qa, qu = q
    names = (str(qa), f"{qa}_dot", str(qu), f"{qu}_dot")
    return System(
        name=name, param_names=tuple(str(s) for s in psyms),
        defaults={str(k): float(v) for k, v in params.items()},
        case=case, module=mod, state_names=names, state_units=tuple(state_units),
        input_unit=input_unit,
        uncertain_fields=tuple(str(s) for s in (uncertain if uncertain is not None else psyms)),
        lqr_x_max=tuple(lqr_x_max) if lqr_x_max is not None else (1.0, 1.0, 1.0, 1.0),
        disturbance_scale=disturbance_scale, u_rated=u_rated, closed_integral=closed,
        sources={**sources, "derivation": key})


def _terms_with(expr, sym) -> list:
    """The additive terms of ``expr`` (expanded) that contain ``sym``."""
    return [t for t in _sympy().Add.make_args(_sympy().expand(expr)) if sym in t.free_symbols]


def _check_class(M, h, V, q, qd, case: str, potential_in_h: bool) -> None:
    """The conditions under which ``M q'' + h = B u`` reaches the strict-feedback chain of
    eq. (8) (derived in docs/normal_form.md, "Which systems reach the chain"); each failure
    is a ConfigError naming the condition and the term that breaks it. (The input condition,
    B = [b, 0], and M free of q_a and of the velocities are checked by the caller.)

    ``potential_in_h``: h was formed from V (a Lagrangian), so a gravity term is named as V's.
    """
    sp = _sympy()
    qa, qu = q
    qad, qud = qd
    where_g = "V" if potential_in_h else "h"
    # (P) no potential coupling: the unactuated row must not depend on q_a, else z2' depends
    # on z1 and the chain is not triangular (gravity acting on both links does this)
    dvu = sp.diff(V, qu)
    bad = _terms_with(dvu, qa) if potential_in_h else []
    if bad and sp.simplify(sp.diff(dvu, qa)) != 0:
        raise ConfigError(
            f"V: the potential couples the coordinates: dV/d{qu} has the term {bad[0]}, which "
            f"depends on the actuated coordinate {qa} (d^2V/(d{qa} d{qu}) = "
            f"{sp.simplify(sp.diff(V, qa, qu))}, not 0). The unactuated equation then depends "
            f"on {qa}, so z2' depends on z1 and no strict-feedback chain (eq. 8) exists; the "
            f"class needs V = V_a({qa}) + V_u({qu}) (gravity on the unactuated link only)")
    hu = sp.expand(h[1])
    if sp.simplify(sp.diff(hu, qa)) != 0:
        raise ConfigError(
            f"h: the unactuated row depends on the actuated coordinate {qa} (the term "
            f"{_terms_with(hu, qa)[0]}), so z2' depends on z1 and no strict-feedback chain "
            f"(eq. 8) exists; h[1] may depend on {qu} and the velocities only")
    # (E) upright at rest is an equilibrium with u = 0
    rest = {qa: 0, qu: 0, qad: 0, qud: 0}
    for i, row in ((1, f"unactuated ({qu})"), (0, f"actuated ({qa})")):
        v = sp.simplify(h[i].subs(rest))
        if v != 0:
            raise ConfigError(
                f"{where_g}: the {row} row of h is {v} at upright at rest (q = 0, q' = 0), "
                f"not 0: upright is not an equilibrium with u = 0"
                + (f" (dV/d{q[i]} must vanish there)" if potential_in_h else ""))
    # (G) gravity acts on the chain at upright: d z2'/d z3 = -(dh_u/dq_u)/m_au at rest is not
    # 0 (else the linearisation at upright is not controllable, and no design of eq. 14 exists)
    stiff = sp.simplify(sp.diff(h[1], qu).subs(rest))
    if stiff == 0:
        raise ConfigError(
            f"{where_g}: d z2'/d z3 = 0 at the origin: gravity does not act on the chain at "
            f"upright (d h_u/d{qu} = 0 at rest"
            + (f", d^2V/d{qu}^2 = 0 there" if potential_in_h else "") + "), so the chain of "
            "eq. (8) is broken at its second link and the linearisation is not controllable")
    # (C) the coupling that carries the input to q_u
    if case == "flat-output" and sp.simplify(M[0, 1]) == 0:
        raise ConfigError(f"M: m_au = 0: with a constant M and no inertia coupling the input "
                          f"never reaches {qu} (the flat output z1 = {qu} + (m_au/m_uu) {qa} "
                          f"does not depend on {qa})")


def _derivation_case(M, h, V, q, qd, params, input_vector):
    """The class's checks before any derivation: every symbol has a value, M depends on
    the positions as a normal form needs, B acts on q_a alone. Returns (case, B)."""
    sp = _sympy()
    qa, qu = q
    qad, qud = qd
    psyms = list(params)
    free = (M.free_symbols | h.free_symbols | V.free_symbols) - {qa, qu, qad, qud}
    unknown = free - set(psyms)
    if unknown:
        raise ConfigError(f"params: no value for the symbol {sorted(map(str, unknown))[0]} of "
                          f"the system")
    for s, v in params.items():
        check_real("params ", str(s), v)
    if M.free_symbols & {qad, qud}:
        raise ConfigError("M: the mass matrix cannot depend on the velocities")
    if qa in M.free_symbols:
        raise ConfigError(f"M: depends on the actuated coordinate {qa}; the library's normal "
                          f"forms need M to depend on the unactuated coordinate {qu} only "
                          f"(shape variable q_u) or on none (shape variable q_a)")
    case = "shape-variable" if qu in M.free_symbols else "flat-output"
    B = sp.Matrix(input_vector if input_vector is not None else [1, 0])
    if B.shape != (2, 1) or sp.simplify(B[1]) != 0:
        raise ConfigError("input_vector: the input must act on the actuated coordinate only "
                          "(B = [b(q), 0])")
    return case, B


def _normal_form_sources(exprs: dict, case: str, Mx, hx, Vx, xu, P, s, h, qu) -> bool:
    """The normal form's functions of q_u into ``exprs`` (eq. 7 for the shape variable,
    the flat output's chain for a constant M); whether z1 has a closed form."""
    sp = _sympy()
    closed = False
    if case == "shape-variable":
        ratio = sp.factor_terms(sp.cancel(Mx[1, 1] / Mx[0, 1]))
        exprs["nf_mau"] = _function_source("nf_mau", [xu, *P], [Mx[0, 1]])
        exprs["nf_ratio"] = _function_source("nf_ratio", [xu, *P], [ratio])
        exprs["nf_dratio"] = _function_source("nf_dratio", [xu, *P], [sp.diff(ratio, xu)])
        a_const = sp.simplify(ratio * sp.cos(xu))
        if xu not in a_const.free_symbols:  # m_uu/m_au = a / cos(q_u): the built-in form
            exprs["nf_a"] = _function_source("nf_a", list(P) or [xu], [a_const])
        integral = _closed_integral(ratio, xu, s)
        if integral is not None:
            exprs["nf_integral"] = _function_source("nf_integral", [xu, *P], [integral])
            closed = True
        zero = sp.Integer(0)
        exprs["nf_z3"] = _function_source("nf_z3", [xu, *P], [zero])
        exprs["nf_z4c"] = _function_source("nf_z4c", [xu, *P], [zero])
        exprs["nf_dz4c"] = _function_source("nf_dz4c", [xu, *P], [zero])
    else:
        if sp.simplify(hx[1] - sp.diff(Vx, xu)) != 0:  # condition F of _check_class
            raise ConfigError(f"h: with a constant M the unactuated row of h must be "
                              f"dV/d{qu} alone (no damping or velocity terms), or the flat "
                              f"output's chain is not exact; it is {sp.simplify(h[1])}")
        ratio = Mx[0, 1] / Mx[1, 1]
        z3 = -sp.diff(Vx, xu) / Mx[1, 1]
        z4c = sp.diff(z3, xu)
        exprs["nf_mau"] = _function_source("nf_mau", [xu, *P], [Mx[0, 1]])
        exprs["nf_ratio"] = _function_source("nf_ratio", [xu, *P], [ratio])
        exprs["nf_dratio"] = _function_source("nf_dratio", [xu, *P], [sp.Integer(0)])
        exprs["nf_z3"] = _function_source("nf_z3", [xu, *P], [z3])
        exprs["nf_z4c"] = _function_source("nf_z4c", [xu, *P], [z4c])
        exprs["nf_dz4c"] = _function_source("nf_dz4c", [xu, *P], [sp.diff(z4c, xu)])
    return closed


def _derive(M, h, V, q, qd, params, input_vector, potential_in_h):
    """The SymPy work: (generated module, case, whether z1 has a closed form)."""
    sp = _sympy()
    qa, qu = q
    qad, qud = qd
    psyms = list(params)
    case, B = _derivation_case(M, h, V, q, qd, params, input_vector)
    _check_class(M, h, V, q, qd, case, potential_in_h)
    # symbols as the generated code names them
    xa, xad, xu, xud, u, fd = sp.symbols("qa qad qu qud u fd", real=True)
    P = sp.symbols(" ".join(f"P{i}" for i in range(len(psyms))) + " _unused",
                   real=True)[:len(psyms)]
    rn = {qa: xa, qad: xad, qu: xu, qud: xud, **dict(zip(psyms, P, strict=True))}
    Mx, hx, Vx, Bx = M.subs(rn), h.subs(rn), V.subs(rn), B.subs(rn)
    rhs_vec = Bx * u + sp.Matrix([0, fd]) - hx
    det = sp.expand(Mx[0, 0] * Mx[1, 1] - Mx[0, 1] ** 2)
    acc_a = (Mx[1, 1] * rhs_vec[0] - Mx[0, 1] * rhs_vec[1]) / det
    acc_u = (Mx[0, 0] * rhs_vec[1] - Mx[0, 1] * rhs_vec[0]) / det
    s = sp.Symbol("s", real=True)
    exprs = {}
    args_x = [xa, xad, xu, xud, u, fd, *P]
    exprs["accelerations"] = _function_source("accelerations", args_x, [acc_a, acc_u])
    exprs["mass"] = _function_source("mass", [xa, xu, *P], [Mx[0, 0], Mx[0, 1], Mx[1, 1]])
    exprs["bias"] = _function_source("bias", [xa, xad, xu, xud, *P], [hx[0], hx[1]])
    exprs["potential"] = _function_source("potential", [xa, xu, *P], [Vx])
    exprs["input_vector"] = _function_source("input_vector", [xa, xu, *P], [Bx[0], Bx[1]])
    closed = _normal_form_sources(exprs, case, Mx, hx, Vx, xu, P, s, h, qu)
    src = _module_source(exprs, len(psyms), closed)
    mod = _load_module(src)
    if case == "shape-variable" and closed:
        closed = _closed_form_agrees(mod, [float(params[p]) for p in psyms])
        if not closed:  # SymPy's closed form does not evaluate to the quadrature: tabulate
            del exprs["nf_integral"]
            mod = _load_module(_module_source(exprs, len(psyms), False))
    return mod, case, closed


def _closed_integral(ratio, q, s):
    """SymPy's int_0^q ratio ds when the ratio is a constant times a function of q alone (its
    real part: the integrand is real), or None. A ratio whose dependence on q mixes with the
    parameters is left to the table: SymPy's answer then branches on the parameters' values
    (a Piecewise) and can take tens of seconds."""
    sp = _sympy()
    coeff, g = ratio.as_independent(q, as_Add=False)
    if g.free_symbols - {q}:
        return None
    F = sp.integrate(g.subs(q, s), (s, 0, q))
    if F.has(sp.Integral) or F.has(sp.Piecewise):
        return None
    return coeff * sp.re(F)


def _closed_form_agrees(mod, vals) -> bool:
    """SymPy's z1 integral against Gauss-Legendre quadrature at points near upright."""
    import warnings

    from scipy.integrate import quad

    for q in (0.1, -0.3, 0.7):
        try:
            with np.errstate(all="ignore"):
                a = complex(mod.nf_integral(q, *vals))
        except (ValueError, ZeroDivisionError, OverflowError):
            return False
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a singular integrand fails the check below
            b = quad(lambda s: float(mod.nf_ratio(s, *vals)), 0.0, q, epsabs=1e-14,
                     epsrel=1e-13)[0]
        if not (abs(a.imag) < 1e-12 and abs(a.real - b) <= 1e-10 * (1 + abs(b))):
            return False
    return True
