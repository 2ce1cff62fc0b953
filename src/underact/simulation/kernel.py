"""The kernel factory: one generic compiled RK4 closed loop, built per combination of parts.

The loop knows no plant, controller, element or metric, and is written once, as plain
Python: :mod:`underact.simulation.loop`. For a combination of part types
(:mod:`underact.parts`), :func:`build_kernel` writes a module with the combination's own
functions (``rhs``: one call per part hook; ``ctrl_check``, ``observe_start``,
``observe_update``), the loop's text and a batch driver into the user's cache directory,
injects the parts' compiled hooks as that module's globals and imports it. numba compiles
the loop there as it stands (the scalar path) and caches it next to that file
(``cache=True``), so a new process loads it instead of compiling it again. The lane path
(:func:`build_lane_kernel`) is the vectorizer's rewrite of that same module's ``run_one``.

The file's name is a digest of everything the machine code depends on: its source (the
loop's included), the combination, the sources of the modules the hooks (and this factory)
reach, and the numba and Python versions (:mod:`underact.simulation.cache`). A change to a
hook's source, or to a helper it calls, gives a new file; a change elsewhere (the CLI, the
studies) does not.

The loop and every hook run without numba's reference counting (``_nrt=False``): the work
arrays are allocated once per batch call in the driver, and every view into them, or into
the per-run rows of the parameter and state tables, costs no atomic operation.

Layout of the int64 vector ``LAY`` (slot numbers are fixed per combination):
``[nx, nx+nw, <element c bounds>, <P bounds per part>, <D bounds>, <ACC bounds>, nz, n_scratch,
n_view]`` (S[n_scratch:n_view]: the state the controller sees with a periodic angle wrapped,
where a gating element asks for it)
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path

import numba
import numpy as np

from ..errors import ConfigError
from ..parts import FASTMATH_SOURCE, STATUS_DOMAIN
from .cache import cache_dir, evict, hook_digest, hook_module, reach_digest, touch
from .loop import META_DIV_TIME, META_N_SAVED, META_STATUS, META_STEPS, META_U_PREV, N_META

__all__ = ["KernelSpec", "build_kernel", "cache_dir", "META_STATUS", "META_DIV_TIME",
           "META_STEPS", "META_N_SAVED", "META_U_PREV", "N_META"]



@dataclass(frozen=True)
class KernelSpec:
    """The part types of a closed loop: their hook functions, in loop order."""

    plant: object  # Hooks with "rhs"
    disturbance: object  # Hooks with "force"
    normal_form: object | None  # Hooks with "in_domain", "to_normal" (None without controller)
    controller: object | None  # Hooks with "law", "check"
    elements: tuple = ()  # Hooks with "sample", "apply"
    observers: tuple = ()  # Hooks with "start", "update"
    sensors: tuple = ()  # at most one: Hooks with "measure" (the controller sees its output)
    gate: int = -1  # index of the element whose d[0] switches the controller on (-1: none)
    # state index of an angle that the gated controller, and the domain checks, see wrapped
    # to [-pi, pi] (parts.wrap_pi): every upright 2 pi k is the same equilibrium (-1: none)
    wrap: int = -1

    def __post_init__(self) -> None:
        """Each part's hooks are of its role's kind (parts.CONTRACT)."""
        roles = [("plant", self.plant, "plant"), ("disturbance", self.disturbance, "disturbance"),
                 ("normal form", self.normal_form, "normal form"),
                 ("controller", self.controller, "controller")]
        roles += [(f"element {i}", e, "element") for i, e in enumerate(self.elements)]
        roles += [(f"observer {i}", o, "observer") for i, o in enumerate(self.observers)]
        roles += [("sensor", m, "sensor") for m in self.sensors]
        for role, hooks, kind in roles:
            if hooks is None and kind in ("normal form", "controller"):
                continue
            got = getattr(hooks, "kind", None)
            if got != kind:
                raise ConfigError(f"{role}: its class's `hooks` must be a {kind}'s "
                                  f"(underact.parts.Hooks({kind!r}, ...)), got "
                                  + (f"a {got}'s" if got else repr(hooks)))

    def hook_functions(self) -> dict:
        """The injected globals: name in the generated source -> dispatcher."""
        g = {"PLANT_RHS": self.plant["rhs"], "DIST_FORCE": self.disturbance["force"]}
        if self.controller is not None:
            g |= {"NF_IN_DOMAIN": self.normal_form["in_domain"],
                  "NF_TO_NORMAL": self.normal_form["to_normal"],
                  "CTRL_LAW": self.controller["law"], "CTRL_CHECK": self.controller["check"]}
        if self.wrap >= 0:
            from ..parts import wrap_pi

            g["WRAP_PI"] = wrap_pi
        for i, e in enumerate(self.elements):
            g |= {f"E{i}_SAMPLE": e["sample"], f"E{i}_APPLY": e["apply"]}
        for i, m in enumerate(self.sensors):
            g |= {f"S{i}_MEASURE": m["measure"]}
        for i, o in enumerate(self.observers):
            g |= {f"O{i}_START": o["start"], f"O{i}_UPDATE": o["update"]}
        return g


@dataclass
class Blocks:
    """The per-run tables of a batch, by part: B rows each. What :meth:`Slots.fill` lays out
    into X, P, D and ACC (the arrays of shape (B, 0) where a part is absent)."""

    x: np.ndarray  # plant states
    p_plant: np.ndarray
    p_dist: np.ndarray
    c: list  # each element's continuous state
    p_elem: list
    d_elem: list
    p_obs: list
    acc: list
    w: np.ndarray | None = None  # controller states (None: no controller)
    p_nf: np.ndarray | None = None
    p_ctrl: np.ndarray | None = None
    p_sens: list = field(default_factory=list)  # at most one sensor
    d_sens: list = field(default_factory=list)
    nz: int = 0  # normal-form coordinates
    n_scratch: int = 0  # the controller's scratch size
    n_view: int = 0  # the wrapped view of the state (nx where the controller sees one)


class Slots:
    """Positions in LAY, assigned in a fixed order for a combination, and :meth:`fill`,
    which lays a batch's :class:`Blocks` out in that order: the one place that order is
    written."""

    def __init__(self, spec: KernelSpec):
        n_e, n_o, n_s = len(spec.elements), len(spec.observers), len(spec.sensors)
        if n_s > 1:
            raise ValueError("a loop has at most one sensor part")
        pos = 0

        def take(k):
            nonlocal pos
            out = list(range(pos, pos + k))
            pos += k
            return out

        self.x_end, self.w_end = take(2)  # X[0:nx], X[nx:nx+nw]
        self.c_end = take(n_e)  # X[.. c_e ..]
        self.p_plant, self.p_dist, self.p_nf, self.p_ctrl = take(4)  # P bounds: end of each
        self.p_sens = take(n_s)
        self.p_elem = take(n_e)
        self.p_obs = take(n_o)
        self.ds_end = take(n_s)  # D: the sensor's discrete state first, then the elements'
        self.d_end = take(n_e)
        self.a_end = take(n_o)
        self.nz, self.n_scratch, self.n_view = take(3)
        self.size = pos

    def fill(self, b: Blocks) -> tuple[np.ndarray, ...]:
        """(LAY, X, P, D, ACC) of a batch: each table the blocks in slot order, C-contiguous,
        and LAY the end of each block."""
        B = b.x.shape[0]
        none = np.zeros((B, 0))
        w = none if b.w is None else b.w
        p_nf = none if b.p_nf is None else b.p_nf
        p_ctrl = none if b.p_ctrl is None else b.p_ctrl
        LAY = np.zeros(self.size, dtype=np.int64)
        regions = [  # (slots, blocks) of each table, in the table's order
            ([self.x_end, self.w_end] + self.c_end, [b.x, w] + b.c),
            ([self.p_plant, self.p_dist, self.p_nf, self.p_ctrl] + self.p_sens + self.p_elem
             + self.p_obs, [b.p_plant, b.p_dist, p_nf, p_ctrl] + b.p_sens + b.p_elem + b.p_obs),
            (self.ds_end + self.d_end, b.d_sens + b.d_elem),
            (self.a_end, b.acc)]
        tables = []
        for slots, arrays in regions:
            if len(slots) != len(arrays):
                raise ValueError("Slots.fill: the blocks do not match the combination")
            pos = 0
            for slot, arr in zip(slots, arrays, strict=True):
                pos += arr.shape[1]
                LAY[slot] = pos
            tables.append(np.ascontiguousarray(np.concatenate(arrays, axis=1)) if arrays
                          else np.ascontiguousarray(none))
        LAY[self.nz] = b.nz
        LAY[self.n_scratch] = b.nz + b.n_scratch
        LAY[self.n_view] = b.nz + b.n_scratch + b.n_view
        X, P, D, ACC = tables
        return LAY, X, P, D, ACC


_TEMPLATE_HEAD = '''\
# Generated by underact.simulation.kernel for one combination of parts; do not edit.
# Parts: {parts}
# save, finish and run_one are underact.simulation.loop's text; rhs, ctrl_check and the observe_*
# functions are this combination's.
import math

import numpy as np
from numba import njit, prange

from underact.parts import STATUS_NONFINITE, STATUS_RUNNING, STATUS_STOPPED, finite_check
from underact.simulation.loop import (META_DIV_TIME, META_N_SAVED, META_STATUS, META_STEPS,
                                      META_U_PREV)

__kernel_machinery__ = True  # the vectorizer's list of rewritten hooks leaves these out
_FM = {fastmath}
is_finite = finite_check()  # never inline math.isfinite under fast-math (see parts.py)


@njit(fastmath=_FM, _nrt=False)
def rhs(k, t, X, dX, LAY, sample, P, D, S):
    """X' into dX; returns (u_cmd, u, flag, status). The parts' views of the tables (no
    reference counting: a view costs a few integer operations)."""
{views}
    x = X[0:LAY[{x_end}]]
    dx = dX[0:LAY[{x_end}]]
'''

_TEMPLATE_BATCH = '''

@njit(nogil=True, fastmath=_FM, cache=True)
def run_batch(X, D, ACC, P, LAY, k_start, k_end, dt, save_every, OUT_T, OUT_X, OUT_U, META,
              b0, b1):
    """run_one for runs b0 .. b1 - 1, without the GIL: the engine runs several such calls on
    its threads (run_blocks; no parfor to compile). Each run's arithmetic is exactly that of
    a single run, so a batch equals a loop of single runs bit for bit."""
    nX = X.shape[1]
    S = np.empty(max(1, LAY[{n_view}]))
    work = np.empty((5, nX))
    for b in range(b0, b1):
        run_one(X[b], D[b], ACC[b], P[b], LAY, k_start, k_end, dt, save_every, OUT_T[b],
                OUT_X[b], OUT_U[b], META[b], S, work[0], work[1], work[2], work[3], work[4])


@njit(nogil=True, fastmath=_FM, parallel=True, cache=True)
def step_each(X, D, ACC, P, LAY, K0, n, dt, save_every, OUT_T, OUT_X, OUT_U, META, idx):
    """run_one for each of the rows idx, row idx[j] from its own step K0[j] for n steps, on
    numba's threads (the stepper, underact.simulation.stepper)."""
    nX = X.shape[1]
    for j in prange(idx.shape[0]):
        b = idx[j]
        S = np.empty(max(1, LAY[{n_view}]))
        work = np.empty((5, nX))
        run_one(X[b], D[b], ACC[b], P[b], LAY, K0[j], K0[j] + n, dt, save_every, OUT_T[b],
                OUT_X[b], OUT_U[b], META[b], S, work[0], work[1], work[2], work[3], work[4])
'''


def _bounds(lo: int | None, hi: int) -> str:
    return f"{'0' if lo is None else f'LAY[{lo}]'}:LAY[{hi}]"


def _part_names(spec: KernelSpec) -> list[str]:
    """``role=module.hook`` of every part of a combination (the generated files' header)."""
    names = [f"plant={_name(spec.plant['rhs'])}", f"disturbance={_name(spec.disturbance['force'])}"]
    if spec.controller is not None:
        names += [f"controller={_name(spec.controller['law'])}",
                  f"normal_form={_name(spec.normal_form['to_normal'])}"]
    names += [f"sensor={_name(m['measure'])}" for m in spec.sensors]
    names += [f"element={_name(e['apply'])}" for e in spec.elements]
    names += [f"observer={_name(o['update'])}" for o in spec.observers]
    return names


def _views(spec: KernelSpec, s: Slots) -> tuple[list, list]:
    """The parts' views of the tables, (name, expression) into P, D, S and ACC: those of the
    right-hand side, and the observers'. The same code slices a run's 1-D rows and a block's
    lane arrays (first axis)."""
    views = [("pp", f"P[{_bounds(None, s.p_plant)}]"), ("pd", f"P[{_bounds(s.p_plant, s.p_dist)}]")]
    if spec.controller is not None:
        views += [("pnf", f"P[{_bounds(s.p_dist, s.p_nf)}]"),
                  ("pc", f"P[{_bounds(s.p_nf, s.p_ctrl)}]"),
                  ("z", f"S[{_bounds(None, s.nz)}]"), ("sc", f"S[{_bounds(s.nz, s.n_scratch)}]")]
        if spec.wrap >= 0:
            views.append(("yv", f"S[{_bounds(s.n_scratch, s.n_view)}]"))
    p_prev, d_prev = s.p_ctrl, None
    for i in range(len(spec.sensors)):
        views += [(f"ps{i}", f"P[{_bounds(p_prev, s.p_sens[i])}]"),
                  (f"ds{i}", f"D[{_bounds(d_prev, s.ds_end[i])}]")]
        p_prev, d_prev = s.p_sens[i], s.ds_end[i]
    for i in range(len(spec.elements)):
        views += [(f"pe{i}", f"P[{_bounds(p_prev, s.p_elem[i])}]"),
                  (f"d{i}", f"D[{_bounds(d_prev, s.d_end[i])}]")]
        p_prev, d_prev = s.p_elem[i], s.d_end[i]
    obs_views, a_prev = [], None
    for i in range(len(spec.observers)):
        obs_views += [(f"po{i}", f"P[{_bounds(p_prev, s.p_obs[i])}]"),
                      (f"acc{i}", f"ACC[{_bounds(a_prev, s.a_end[i])}]")]
        p_prev, a_prev = s.p_obs[i], s.a_end[i]
    return views, obs_views


def _controller_lines(spec: KernelSpec, s: Slots) -> list[str]:
    """rhs's lines from the controller's state to u_cmd: the sensor, the gate, the domain
    checks, the normal form and the law (eq. 7 and the law's own equations)."""
    g = spec.gate
    body = [f"    w = X[LAY[{s.x_end}]:LAY[{s.w_end}]]",
            f"    dw = dX[LAY[{s.x_end}]:LAY[{s.w_end}]]"]
    if spec.sensors:  # the controller sees the measured state y, held between samples
        body += ["    if sample:",
                 "        S0_MEASURE(k, t, x, ds0, ps0)",
                 f"    y = ds0[0:LAY[{s.x_end}]]"]
    else:
        body.append("    y = x")
    ind = "    "
    if g >= 0:  # the gating element decides first whether the controller acts
        c_lo = s.w_end if g == 0 else s.c_end[g - 1]
        body += ["    if sample:",
                 f"        E{g}_SAMPLE(k, t, 0.0, x, X[LAY[{c_lo}]:LAY[{s.c_end[g]}]], d{g}, "
                 f"pe{g})",
                 f"    if d{g}[0] == 0.0:  # not in charge: the controller rests",
                 "        for j in range(dw.shape[0]):",
                 "            dw[j] = 0.0",
                 "        u_cmd = 0.0",
                 "    else:"]
        ind = "        "
    if spec.wrap >= 0 and g < 0:
        raise ValueError("a wrapped angle needs a gating element")

    def in_domain(src):
        """The domain check of state ``src``; with a wrapped angle on its copy in yv."""
        if spec.wrap < 0:
            return [f"{ind}if not NF_IN_DOMAIN({src}, pnf):",
                    f"{ind}    return 0.0, 0.0, 0.0, {STATUS_DOMAIN}"]
        iw = int(spec.wrap)
        return [f"{ind}for j in range(yv.shape[0]):",
                f"{ind}    yv[j] = {src}[j]",
                f"{ind}yv[{iw}] = WRAP_PI({src}[{iw}])",
                f"{ind}if not NF_IN_DOMAIN(yv, pnf):",
                f"{ind}    return 0.0, 0.0, 0.0, {STATUS_DOMAIN}"]

    # the true state, then the measured one; yv ends as the controller's (wrapped) view
    body += in_domain("x") + (in_domain("y") if spec.sensors else [])
    y_ctrl = "yv" if spec.wrap >= 0 else "y"
    return body + [f"{ind}NF_TO_NORMAL({y_ctrl}, pnf, z)",
                   f"{ind}u_cmd = CTRL_LAW(t, {y_ctrl}, z, w, pc, dw, sc)"]


def _rhs_lines(spec: KernelSpec, s: Slots) -> list[str]:
    """rhs's body after its views: the controller, the elements in order, the disturbance
    and the plant (eq. 1)."""
    if spec.gate >= 0 and spec.controller is None:
        raise ValueError("a gating element needs a controller")
    body = _controller_lines(spec, s) if spec.controller is not None else ["    u_cmd = 0.0"]
    body += ["    u = u_cmd", "    flag = 0.0"]
    c_prev = s.w_end
    for i in range(len(spec.elements)):
        body += [f"    c{i} = X[LAY[{c_prev}]:LAY[{s.c_end[i]}]]",
                 f"    dc{i} = dX[LAY[{c_prev}]:LAY[{s.c_end[i]}]]"]
        if i != spec.gate:  # the gating element sampled before the controller
            body += ["    if sample:",
                     f"        E{i}_SAMPLE(k, t, u, x, c{i}, d{i}, pe{i})"]
        body += [f"    u, f{i} = E{i}_APPLY(t, u, x, c{i}, d{i}, pe{i}, dc{i})",
                 f"    if f{i} > flag:",
                 f"        flag = f{i}"]
        c_prev = s.c_end[i]
    return body + ["    fd = DIST_FORCE(t, pd)",
                   "    PLANT_RHS(t, x, u, fd, pp, dx)",
                   "    return u_cmd, u, flag, 0"]


_NJIT = "\n\n@njit(fastmath=_FM, _nrt=False)\n"


def _loop_functions(spec: KernelSpec, s: Slots, obs_views: list) -> str:
    """ctrl_check, observe_start and observe_update of a combination (the loop's calls
    besides rhs; see underact.simulation.loop)."""
    if spec.controller is not None:
        check = (f"    return CTRL_CHECK(X[LAY[{s.x_end}]:LAY[{s.w_end}]], "
                 f"P[{_bounds(s.p_nf, s.p_ctrl)}])")
    else:
        check = "    return 0"
    start = [f"    {n} = {e}" for n, e in obs_views]
    update = list(start) + ["    stop = False"]
    for i in range(len(spec.observers)):
        start.append(f"    O{i}_START(acc{i}, po{i}, 0.0, X, u, u_cmd, flag)")
        update += [f"    if O{i}_UPDATE(acc{i}, po{i}, t, dt, X, u, u_cmd, flag):",
                   "        stop = True"]
    return (_NJIT + "def ctrl_check(X, P, LAY):\n" + check + "\n"
            + _NJIT + "def observe_start(ACC, P, LAY, X, u, u_cmd, flag):\n"
            + "\n".join(start or ["    pass"]) + "\n"
            + _NJIT + "def observe_update(ACC, P, LAY, t, dt, X, u, u_cmd, flag):\n"
            + "\n".join(update + ["    return stop"]) + "\n")


def generate_source(spec: KernelSpec) -> tuple[str, Slots]:
    """The kernel module's source for a combination, and its LAY slot numbers: the
    combination's rhs and loop functions, the loop (underact.simulation.loop.run_one, its
    text as it stands) and the batch driver."""
    s = Slots(spec)
    views, obs_views = _views(spec, s)
    src = _TEMPLATE_HEAD.format(parts="; ".join(_part_names(spec)), fastmath=FASTMATH_SOURCE,
                                views="\n".join(f"    {n} = {e}" for n, e in views),
                                x_end=s.x_end)
    src += "\n".join(_rhs_lines(spec, s)) + "\n" + _loop_functions(spec, s, obs_views)
    src += _loop_source()
    return src + _TEMPLATE_BATCH.format(n_view=s.n_view), s


# run_one is compiled into its callers (run_batch, step_each), never on its own
# (the lane kernel's run_one the same way, into run_lanes). numba optimizes and generates the
# machine code of every function it compiles, once for itself and again inside each caller:
# run_one's own copy, which nothing calls, cost 1.5-2 s of LLVM time per kernel. Measured on
# the second kernel of a process (the benchmark loop with a saturation added, its hooks
# already compiled), in pairs run side by side on the two cores, swapped: 7.2-10.4 s against
# 8.4-11.9 scalar, 7.6-11.5 against 9.8-11.2 on 4 lanes (7 of 8 pairs faster); on the
# robustness suite's test fixture (7 kernels) no difference beyond this host's noise. The
# bits are the same (trajectories and metrics of 64 runs of the benchmark loop, both paths),
# and so is the run time (benchmarks/compare_commits.py: 1.00 lanes, 1.07 scalar).
_NJIT_INLINE = "\n\n@njit(fastmath=_FM, _nrt=False, inline='always')\n"


def _loop_source() -> str:
    """The text of the run loop's functions (underact.simulation.loop.LOOP_FUNCTIONS), each
    compiled without reference counting; run_one into its callers."""
    import inspect
    import textwrap

    from . import loop

    return "".join((_NJIT_INLINE if name == "run_one" else _NJIT)
                   + textwrap.dedent(inspect.getsource(getattr(loop, name)))
                   for name in loop.LOOP_FUNCTIONS)


# the modules whose source shapes every generated kernel beside the hooks' own
_MACHINERY = ("underact.simulation.kernel", "underact.simulation.loop",
              "underact.simulation.lanes", "underact.simulation.vectorize")


def _name(dispatcher) -> str:
    f = dispatcher.py_func
    return f"{f.__module__}.{f.__qualname__}"


@dataclass(frozen=True)
class Kernel:
    """A built kernel: the compiled batch function and its LAY slot numbers."""

    run_batch: object
    step_each: object  # run_one for rows, each from its own step (the stepper)
    slots: Slots
    key: str
    path: Path
    source: str
    namespace: dict = field(default_factory=dict, repr=False)  # the module's (its run_one)


_BUILT: dict[str, Kernel] = {}
_LOCK = threading.Lock()


def _kernel_key(src: str, hooks: dict, extra: str = "") -> str:
    """The digest naming a generated kernel: its source, every hook's name, the sources of
    the modules the hooks and this kernel factory reach (:func:`.cache.reach`), the numba
    and Python versions (and ``extra``)."""
    h = hashlib.sha256(src.encode())
    modules = set(_MACHINERY)
    for name in sorted(hooks):
        mod = hook_module(hooks[name])
        h.update(f"{name}={_name(hooks[name])}".encode())
        if mod is None:  # a hook made by exec: its own code
            h.update(hook_digest(hooks[name]).encode())
        else:
            modules.add(mod)
    h.update(reach_digest(modules).encode())
    h.update(f"numba {numba.__version__} python {sys.version}{extra}".encode())
    return h.hexdigest()[:24]


def _import_generated(path: Path, src: str, mod_name: str, globals_: dict):
    """Write ``src`` to ``path`` (atomically, unless it is there already) and import it as
    ``mod_name`` with ``globals_`` injected (numba's cache loader imports it by that name).
    A new file may evict the least recently used entries (:func:`.cache.evict`)."""
    new = not path.exists() or path.read_text() != src
    if new:
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".py.tmp")
        with os.fdopen(fd, "w") as fh:
            fh.write(src)
        os.replace(tmp, path)  # atomic: another process never sees half a file
        evict(directory=path.parent)
    else:
        touch(path)  # the eviction's clock: last used now
    spec_ = importlib.util.spec_from_file_location(mod_name, path)
    mod = importlib.util.module_from_spec(spec_)
    mod.__dict__.update(globals_)
    sys.modules[mod_name] = mod
    spec_.loader.exec_module(mod)
    return mod


def build_kernel(spec: KernelSpec) -> Kernel:
    """The kernel of a combination of parts: generated, imported, compiled on first call."""
    src, slots = generate_source(spec)
    hooks = spec.hook_functions()
    key = _kernel_key(src, hooks)
    with _LOCK:
        if key in _BUILT:
            return _BUILT[key]
        path = cache_dir() / f"k_{key}.py"
        # the parts' compiled hooks, as the module's globals
        mod = _import_generated(path, src, f"underact_kernel_{key}", hooks)
        kernel = Kernel(run_batch=mod.run_batch, step_each=mod.step_each, slots=slots, key=key,
                        path=path, source=src,
                        namespace=mod.__dict__)
        _BUILT[key] = kernel
        return kernel


# --- the lane path ------------------------------------------------------------------------------
_LANE_HEAD = '''\
# Generated by underact.simulation.kernel: the lane version ({width} runs per vector, {vectors}
# vector(s) per block) of one combination of parts; do not edit. Parts: {parts}
# Vectorized: {vectorized}
# Lane by lane: {fallbacks}
import math

import numpy as np
import numba
from numba import njit, prange

_FM = {fastmath}

'''

_LANE_BATCH = '''

@njit(nogil=True, fastmath=_FM, cache=True)
def run_lanes(XL, DL, ACCL, PL, LAY, k_start, k_end, dt, save_every, OUT_T, OUT_X, OUT_U, META,
              NU, B, blk0, blk1):
    """The lane version of run_one for blocks blk0 .. blk1 - 1 of W runs, without the GIL
    (the engine runs several such calls on its threads: no parfor to compile). XL, DL, ACCL,
    PL: (blocks, entries, W); OUT_* and META: by run, a block's runs their rows b0 .. b0 + nb
    - 1; NU: (blocks, 1), set when a block needs the scalar path."""
    nX = XL.shape[1]
    S = np.empty((max(1, LAY[{n_view}]), W))
    work = np.empty((5, nX, W))
    for blk in range(blk0, blk1):
        if NU[blk, 0] == 0.0:
            b0 = blk * W
            nb = min(W, B - b0)
            m = V_mbc(False)
            for lane in range(nb):
                m = V_minsert(m, lane, True)
            {run_one}(XL[blk], DL[blk], ACCL[blk], PL[blk], LAY, k_start, k_end, dt, save_every,
                      OUT_T[b0:b0 + nb], OUT_X[b0:b0 + nb], OUT_U[b0:b0 + nb], META[b0:b0 + nb],
                      S, work[0], work[1], work[2], work[3], work[4], m, NU[blk])


@njit(nogil=True, fastmath=_FM, parallel=True, cache=True)
def step_rows(X, D, ACC, P, LAY, ROWS, K_ROW, K_BLOCK, n, dt, save_every, OUT_T, OUT_X, OUT_U,
              META, NU):
    """run_lanes over blocks of rows of per-run tables (X, D, ACC, P, OUT_*, META: a row per
    run), for the stepper (underact.simulation.stepper): block blk's rows ROWS[blk] (-1: an
    idle lane, only at its end) gathered into lane tables, run from step K_BLOCK[blk] for n
    steps and scattered back, each row's step count, failure time and last saved time
    shifted to its own step K_ROW[blk, lane]. A block whose rows differ in a loop bound is
    flagged in NU and left alone (the caller runs it on the scalar path)."""
    nX, nS = X.shape[1], OUT_T.shape[1]
    for blk in prange(ROWS.shape[0]):
        XL, DL = np.empty((1, nX, W)), np.empty((1, D.shape[1], W))
        AL, PL = np.empty((1, ACC.shape[1], W)), np.empty((1, P.shape[1], W))
        OT, OX, OU = np.empty((W, nS)), np.empty((W, nS, nX)), np.empty((W, nS))
        MT = np.empty((W, META.shape[1]))
        nb = 0
        for lane in range(W):
            b = ROWS[blk, lane]
            if b >= 0:
                nb += 1
            else:  # an idle lane: a copy of the block's first row, never active
                b = ROWS[blk, 0]
            XL[0, :, lane], DL[0, :, lane] = X[b], D[b]
            AL[0, :, lane], PL[0, :, lane] = ACC[b], P[b]
            OT[lane], OX[lane], OU[lane], MT[lane] = OUT_T[b], OUT_X[b], OUT_U[b], META[b]
        ks = K_BLOCK[blk]
        run_lanes(XL, DL, AL, PL, LAY, ks, ks + n, dt, save_every, OT, OX, OU, MT,
                  NU[blk:blk + 1], nb, 0, 1)
        if NU[blk, 0] != 0.0:
            continue
        for lane in range(nb):
            b = ROWS[blk, lane]
            ran = META[b, {status}] == 0.0
            saved = META[b, {n_saved}]
            X[b], D[b], ACC[b] = XL[0, :, lane], DL[0, :, lane], AL[0, :, lane]
            OUT_T[b], OUT_X[b], OUT_U[b], META[b] = OT[lane], OX[lane], OU[lane], MT[lane]
            if ran:  # run_one's k steps, a failed step's (k + 1) dt, its sample's k dt
                steps = META[b, {steps}] + (K_ROW[blk, lane] - ks)
                META[b, {steps}] = steps
                if META[b, {status}] != 0.0:  # it ended in this call
                    if META[b, {div_time}] != 0.0:
                        META[b, {div_time}] = (steps + 1.0) * dt
                    if META[b, {n_saved}] > saved:
                        OUT_T[b, int(META[b, {n_saved}]) - 1] = steps * dt
'''


@dataclass(frozen=True)
class LaneKernel:
    """A built lane kernel: ``run_lanes`` over blocks of ``width`` runs
    (:func:`underact.simulation.lanes.block_width` of the path), and what of the parts was
    vectorized (the rest runs lane by lane)."""

    run_lanes: object
    step_rows: object  # run_lanes over blocks of per-run rows, each from its own step
    slots: Slots
    key: str
    path: Path
    source: str
    width: int
    vectorized: tuple
    fallbacks: tuple
    body: str = ""  # the driver's source (opcount.py runs it as Python)
    lane_source: str = ""  # the lane functions' source
    globals: dict | None = None


_BUILT_LANES: dict[str, LaneKernel] = {}
LANE_RUNNER = None  # opcount.count_operations: run the lane kernels as counting Python


def _lane_source(spec: KernelSpec, width: int, vectors: int):
    """The lane module's head and driver, the LaneModule holding the lane versions, and the
    slots: the vectorizer's rewrite of the scalar kernel's run_one (and, through it, of rhs,
    the loop functions and every hook they call)."""
    from .vectorize import Kind, LaneModule

    kern = build_kernel(spec)  # the scalar module: imported, nothing compiled
    mod = LaneModule(width, vectors)
    a, r = Kind.A, Kind.R
    kinds = (a, a, a, a, Kind.UA, Kind.UI, Kind.UI, Kind.U, Kind.UI, r, r, r, r, a, a, a, a, a, a)
    from .loop import WORK

    run_name, _ = mod.function(kern.namespace["run_one"], kinds, globals_=kern.namespace,
                               work=WORK, inline=True)
    head = _LANE_HEAD.format(width=width, vectors=vectors, parts="; ".join(_part_names(spec)),
                             vectorized=", ".join(sorted(set(mod.vectorized))) or "-",
                             fallbacks="; ".join(mod.fallbacks) or "-",
                             fastmath=FASTMATH_SOURCE)
    body = _LANE_BATCH.format(n_view=kern.slots.n_view, run_one=run_name, status=META_STATUS,
                              steps=META_STEPS, n_saved=META_N_SAVED, div_time=META_DIV_TIME)
    return head, body, mod, kern.slots


def build_lane_kernel(spec: KernelSpec, width: int) -> LaneKernel:
    """The lane kernel of a combination of parts for vectors of ``width`` runs, as many of
    them per block as the path takes (:data:`underact.simulation.lanes.BLOCK_VECTORS`):
    generated by the vectorizer from the parts' scalar hooks, imported, compiled on first call
    and cached like :func:`build_kernel`."""
    from .lanes import BLOCK_VECTORS

    vectors = BLOCK_VECTORS[width]
    head, body, mod, slots = _lane_source(spec, width, vectors)
    lane_src = mod.source()
    # the lane functions are compiled once per process and shared by every kernel (their
    # names are digests of their code); the file shows them, for reading, as comments
    src = (head + "# --- the lane versions of the hooks (compiled in a namespace shared by every "
           "kernel) ---\n" + "\n".join("# " + line if line else "#"
                                         for line in lane_src.splitlines()) + "\n" + body)
    hooks = spec.hook_functions()
    key = _kernel_key(src, hooks, f" lanes {width}" + (f"x{vectors}" if vectors != 1 else ""))
    with _LOCK:
        if key in _BUILT_LANES:
            return _BUILT_LANES[key]
        path = cache_dir() / f"kl_{key}.py"
        m = _import_generated(path, src, f"underact_lanes_{key}", {**mod.globals, **hooks})
        kernel = LaneKernel(run_lanes=m.run_lanes, step_rows=m.step_rows, slots=slots, key=key,
                            path=path, source=src,
                            width=width * vectors, vectorized=tuple(sorted(set(mod.vectorized))),
                            fallbacks=tuple(mod.fallbacks), body=body,
                            lane_source=lane_src, globals=dict(mod.globals))
        _BUILT_LANES[key] = kernel
        return kernel


def run_blocks(run, args: tuple, n_blk: int) -> None:
    """``run(*args, first, end)`` over blocks (of lanes) or runs 0 .. n_blk - 1, on numba's
    number of threads: the compiled function releases the GIL, and the work goes out in
    chunks of a few, so that a thread whose runs stopped early takes more, and Ctrl-C waits
    only for the chunks already running."""
    threads = min(numba.get_num_threads(), n_blk)
    if threads <= 1:
        run(*args, 0, n_blk)
        return
    from concurrent.futures import ThreadPoolExecutor

    step = max(1, n_blk // (16 * threads))
    chunks = [(b, min(n_blk, b + step)) for b in range(0, n_blk, step)]
    pool = ThreadPoolExecutor(max_workers=threads)
    try:
        for f in [pool.submit(run, *args, b0, b1) for b0, b1 in chunks]:
            f.result()
    except BaseException:  # Ctrl-C: the chunks not started are dropped, not waited for
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
