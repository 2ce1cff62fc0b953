"""One entry point for closed-loop simulation: :func:`simulate` over a batch of runs.

A single run is a batch of one. Inputs broadcast: one plant, controller, initial state or
disturbance serves every run, or give one per run. Every run of a batch shares the part
*types* (one compiled kernel, :mod:`underact.simulation.kernel`); their parameters, initial
states and designs may differ.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np

from .._version import __version__
from ..controllers.base import check_part_class
from ..controllers.wrapped import unwrap
from ..disturbances.sine import SineDisturbance
from ..errors import ConfigError, NormalFormError
from ..observers.standard import ObserverContext, default_observers
from ..parts import STATUS_DOMAIN, STATUS_NONFINITE, STATUS_STOPPED
from ..registry import plant_for
from . import kernel as K
from .table import RunTable

__all__ = ["simulate", "RunInfo", "engine_width"]


@dataclass(frozen=True)
class RunInfo:
    """What an observer's ``columns`` may know about how a run ended."""

    dt: float
    t_end: float
    t_reached: float
    diverged: bool
    stopped_early: bool
    state_names: tuple
    position_indices: tuple


def _positive(name: str, v) -> float:
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected a number, got {v!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise ConfigError(f"{name}: must be finite and > 0, got {v!r}")
    return v


def _as_list(value) -> list:
    """``value`` as given per run (a list or tuple), or as the one value for every run."""
    return list(value) if isinstance(value, (list, tuple)) else [value]


def _broadcast(name: str, vals: list, B: int) -> list:
    if len(vals) == 1:
        return vals * B
    if len(vals) != B:
        raise ConfigError(f"{name}: expected one or {B} values, got {len(vals)}")
    return vals


def _same_type(name: str, objs: list) -> type:
    types = {type(o) for o in objs}
    if len(types) != 1:
        raise ConfigError(f"{name}: every run of a batch must use the same type, got "
                          f"{', '.join(sorted(t.__name__ for t in types))}")
    return types.pop()


def _equal_sizes(name: str, arrays: list[np.ndarray], what: str) -> np.ndarray:
    sizes = {len(a) for a in arrays}
    if len(sizes) != 1:
        raise ConfigError(f"{name}: every run of a batch must have the same {what}, got sizes "
                          f"{sorted(sizes)}")
    return np.stack(arrays) if arrays[0].size else np.zeros((len(arrays), 0))


def simulate(
    plant,
    controller=None,
    x0=None,
    *,
    elements: tuple = (),
    sensor=None,
    disturbance=None,
    observers: tuple | None = None,
    t_final: float = 10.0,
    dt: float = 1e-4,
    save_every: int | None = None,
    stop_on_settle: bool = False,
    settle_tol: float = 1e-3,
    settle_hold: float = 1.0,
    residual_window: float = 2.0,
    seeds=None,
    labels: dict | None = None,
    progress: bool = False,
    lanes: int | None = None,
) -> RunTable:
    """Simulate closed loops with the compiled RK4 kernel; one row per run.

    Parameters
    ----------
    plant : plant, plant parameters, or a list of them (one per run)
        The *true* plants (the controllers hold their own nominal models).
    controller : controller, list of controllers, or None
        None simulates the unforced plant (u = 0). A ``Saturated``/``Wrapped`` controller
        brings its elements.
    x0 : array (n,) or (B, n)
        Initial plant states.
    elements : tuple of elements, or a list of such tuples (one per run)
        Loop elements after the controller's own (e.g. a zero-order hold): one tuple for
        every run, or a list of B tuples, one per run (the same types in the same order;
        their parameters may differ, e.g. each run's own motor).
    sensor : sensor part or list, optional
        What the controller sees instead of the true state (e.g.
        :class:`~underact.sensors.lab.LabSensors`: sampled, quantized, noisy positions and
        filtered velocities), one for every run or one per run; the true state by default.
    disturbance : disturbance or list, optional
        Generalised force on the unactuated coordinate; none by default.
    observers : tuple of observers, optional
        The metrics; by default :func:`~underact.observers.standard.default_observers`
        with ``settle_tol``, ``settle_hold``, ``residual_window`` and ``stop_on_settle``.
    t_final, dt : float
        Horizon and step (s); ``t_final/dt`` is rounded to a whole number of steps.
    save_every : int or None
        Keep one sample every this many steps (None: the first and last only).
    stop_on_settle : bool
        Stop a run once it has stayed settled for ``settle_hold`` seconds (its residuals
        are then not measured).
    seeds : int or list, optional
        Recorded with each row (the seed its draw came from).
    labels : dict, optional
        Extra columns, each a value for all runs or a list of one per run.
    progress : bool
        Show a progress bar on stderr.
    lanes : int or None
        Runs per SIMD vector: None picks the widest this machine runs (8 with AVX-512, 4
        with AVX2) for a batch of at least that many runs, else the scalar path (also where
        glibc's vector math library is missing, which is said once); 1 forces the scalar
        path, 4 or 8 a width. Both
        paths give the same outcomes (:mod:`underact.simulation.vectorize`).

    Returns
    -------
    RunTable
        One row per run. A run stops at divergence (the state leaves the normal form's
        domain, stops being finite, or the controller's own check fails) and reports its
        time and reason; no nan is stored in a trajectory.
    """
    loop = _resolve(plant, controller, x0, elements=elements, sensor=sensor,
                    disturbance=disturbance, observers=observers, t_final=t_final, dt=dt,
                    save_every=save_every, stop_on_settle=stop_on_settle,
                    settle_tol=settle_tol, settle_hold=settle_hold,
                    residual_window=residual_window)
    packed = _pack(loop)
    label = labels.get("label", "simulate") if isinstance(labels, dict) else "simulate"
    out = _run(loop, packed, lanes=lanes, progress=progress, label=label)
    return _tabulate(loop, packed, out, seeds=seeds, labels=labels)


# --- stage 1: resolve the inputs into one loop of B runs ---------------------------------------
@dataclass
class _Loop:
    """The resolved inputs: B runs of the same part types, every check passed."""

    B: int
    dt: float
    n_steps: int
    save_every: int
    keep: bool  # save_every was given
    x0: list
    plants: list
    inner: list  # the controllers without their elements (None per run: open loop)
    nfs: list
    dists: list
    elems: list  # per run: the controller's own elements, then the loop's
    sensors: list
    obs: tuple
    ctx: ObserverContext
    gate: int
    wrap: int

    @property
    def closed(self) -> bool:
        return self.inner[0] is not None

    @property
    def has_sensor(self) -> bool:
        return self.sensors[0] is not None

    @property
    def nx(self) -> int:
        return self.plants[0].n_states

    @property
    def n_w(self) -> int:
        return self.inner[0].n_states if self.closed else 0


def _steps(t_final, dt, save_every) -> tuple[float, int, int, bool]:
    dt = _positive("dt", dt)
    t_final = _positive("t_final", t_final)
    n_steps = int(round(t_final / dt))
    if n_steps < 1:
        raise ConfigError(f"t_final: must be at least one step dt = {dt}, got {t_final!r}")
    keep = save_every is not None
    if save_every is None:
        save_every = n_steps + 1
    if isinstance(save_every, bool) or not isinstance(save_every, (int, np.integer)) \
            or save_every < 1:
        raise ConfigError(f"save_every: must be an integer >= 1 or None, got {save_every!r}")
    return dt, n_steps, int(save_every), keep


def _resolve(plant, controller, x0, *, elements, sensor, disturbance, observers, t_final, dt,
             save_every, stop_on_settle, settle_tol, settle_hold, residual_window) -> _Loop:
    dt, n_steps, save_every, keep = _steps(t_final, dt, save_every)
    if x0 is None:
        raise ConfigError("x0: give the initial state")
    plants, ctrls, dists = _as_list(plant), _as_list(controller), _as_list(disturbance)
    try:
        x0 = np.asarray(x0, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError("x0: expected numbers") from None
    per_run_elements = isinstance(elements, list) and bool(elements) and all(
        isinstance(e, (list, tuple)) for e in elements)
    B = max({len(plants), len(ctrls), len(dists), 1 if x0.ndim == 1 else x0.shape[0],
             len(elements) if per_run_elements else 1})
    plants, x0 = _resolve_plants(plants, x0, B)
    ctrls = _broadcast("controller", ctrls, B)
    dists = [SineDisturbance() if d is None else d for d in _broadcast("disturbance", dists, B)]
    _same_type("disturbance", dists)
    run_elems = ([tuple(e) for e in _broadcast("elements", elements, B)] if per_run_elements
                 else [tuple(elements)] * B)
    inner, elems = _resolve_controllers(ctrls, run_elems)
    sensors = _resolve_sensors(sensor, B, closed=inner[0] is not None)
    gate, wrap = _gate(elems[0])
    p0 = plants[0]
    ctx = ObserverContext(dt=dt, t_final=n_steps * dt, state_names=tuple(p0.state_names),
                          position_indices=tuple(p0.position_indices),
                          periodic_indices=(wrap,) if wrap >= 0 else ())
    obs = tuple(observers) if observers is not None else default_observers(
        settle_tol=settle_tol, settle_hold=settle_hold, residual_window=residual_window,
        stop_on_settle=stop_on_settle)
    nfs = _resolve_normal_forms(inner, x0, gate)
    return _Loop(B=B, dt=dt, n_steps=n_steps, save_every=save_every, keep=keep, x0=x0,
                 plants=plants, inner=inner, nfs=nfs, dists=dists, elems=elems,
                 sensors=sensors, obs=obs, ctx=ctx, gate=gate, wrap=wrap)


def _resolve_plants(plants: list, x0: np.ndarray, B: int) -> tuple[list, list]:
    plants = [plant_for(p) for p in _broadcast("plant", plants, B)]
    _same_type("plant", plants)
    check_part_class(plants[0], "plant")
    nx = plants[0].n_states
    if x0.ndim == 1:
        x0 = np.broadcast_to(x0, (B,) + x0.shape)
    if x0.ndim != 2 or x0.shape[1] != nx:
        names = ", ".join(plants[0].state_names)
        raise ConfigError(f"x0: expected {nx} values [{names}] (or one row per run), got shape "
                          f"{x0.shape}")
    x0 = _broadcast("x0", list(x0), B)
    if not np.all(np.isfinite(np.stack(x0))):
        raise ConfigError("x0: must be finite")
    return plants, x0


def _resolve_controllers(ctrls: list, run_elems: list) -> tuple[list, list]:
    """Each run's controller without its elements, and its elements (the controller's own
    first, then the loop's)."""
    closed = ctrls[0] is not None
    if any((c is None) != (not closed) for c in ctrls):
        raise ConfigError("controller: a batch cannot mix runs with and without a controller")
    inner, elems = [], []
    for c, extra in zip(ctrls, run_elems, strict=True):
        base, own = unwrap(c) if closed else (None, ())
        inner.append(base)
        elems.append(tuple(own) + extra)
    if len({tuple(type(e) for e in es) for es in elems}) != 1:
        raise ConfigError("elements: every run of a batch must have the same loop elements "
                          "(types and order)")
    return inner, elems


def _resolve_sensors(sensor, B: int, *, closed: bool) -> list:
    sensors = _broadcast("sensor", _as_list(sensor), B)
    if any((m is None) != (sensors[0] is None) for m in sensors):
        raise ConfigError("sensor: a batch cannot mix runs with and without a sensor")
    if sensors[0] is not None:
        if not closed:
            raise ConfigError("sensor: a sensor needs a controller (it feeds the controller)")
        _same_type("sensor", sensors)
    return sensors


def _gate(elems: tuple) -> tuple[int, int]:
    """The element that switches the controller on and off (-1: none), and the state index
    of the angle it catches at every upright (-1: none): the controller, the domain checks
    and the observers then see that angle wrapped to [-pi, pi]."""
    gates = [i for i, e in enumerate(elems) if getattr(e, "gates_controller", False)]
    if len(gates) > 1:
        raise ConfigError("elements: at most one element may switch the controller on and off")
    gate = gates[0] if gates else -1
    if gate >= 0 and elems[gate].n_continuous:
        raise ConfigError("elements: a switching element cannot have continuous state")
    wrap = int(getattr(elems[gate], "wraps_angle", -1)) if gate >= 0 else -1
    return gate, wrap


def _resolve_normal_forms(inner: list, x0: list, gate: int) -> list:
    """Each run's normal form (None per run in open loop); x0 must lie in its domain unless
    an element decides when the controller starts."""
    B = len(inner)
    if inner[0] is None:
        return [None] * B
    _same_type("controller", inner)
    check_part_class(inner[0], "controller")
    nfs = [c.normal_form for c in inner]
    _same_type("normal form", nfs)
    for b, nf in enumerate(nfs):
        if gate < 0 and not bool(nf.in_domain(x0[b])):
            nf.check_domain(x0[b], "x0" if B == 1 else f"x0 (run {b})")
            raise NormalFormError(f"x0: run {b} is outside the normal form's domain")
    if len({c.n_states for c in inner}) != 1:
        raise ConfigError("controller: every run of a batch must have the same state size")
    return nfs


# --- stage 2: pack the parts' tables and the layout ---------------------------------------------
@dataclass
class _Packed:
    """The kernel and its tables: per-run rows of X (plant, controller, elements' c), D
    (sensor, elements), ACC (observers) and P (every part), and the layout LAY."""

    spec: K.KernelSpec
    kernel: object
    LAY: np.ndarray
    X: np.ndarray
    D: np.ndarray
    ACC: np.ndarray
    P: np.ndarray
    d_bounds: np.ndarray  # D's columns: the sensor's, then each element's, from d_bounds[i]
    acc_bounds: np.ndarray  # ACC's columns: observer i's from acc_bounds[i] to [i + 1]


def _rows(name: str, values, what: str) -> np.ndarray:
    return _equal_sizes(name, [np.asarray(v, float) for v in values], what)


def _pack(loop: _Loop) -> _Packed:
    B, dt, nx, n_w = loop.B, loop.dt, loop.nx, loop.n_w
    es0 = loop.elems[0]
    blocks = K.Blocks(
        x=np.stack(loop.x0),
        p_plant=_rows("plant", [p.packed() for p in loop.plants], "parameter layout"),
        p_dist=_rows("disturbance", [d.packed() for d in loop.dists], "parameter layout"),
        c=[np.zeros((B, e.n_continuous)) for e in es0],
        p_elem=[_rows(f"element {i}", [es[i].packed(dt=dt) for es in loop.elems],
                      "parameter layout") for i in range(len(es0))],
        d_elem=[_rows(f"element {i}", [es[i].initial_discrete() for es in loop.elems],
                      "discrete state size") for i in range(len(es0))],
        p_obs=[np.tile(np.asarray(o.packed(loop.ctx), float), (B, 1)) for o in loop.obs],
        acc=[np.tile(np.asarray(o.initial(loop.ctx), float), (B, 1)) for o in loop.obs])
    if loop.closed:
        inner = loop.inner
        blocks.p_nf = _rows("normal form", [n.packed() for n in loop.nfs], "parameter layout")
        blocks.p_ctrl = _rows("controller", [c.packed() for c in inner],
                              "parameter layout (e.g. the same number of RBF centres)")
        scratch = {c.scratch_size() for c in inner}
        if len(scratch) != 1:
            raise ConfigError("controller: every run of a batch must need the same scratch size")
        blocks.nz, blocks.n_scratch = loop.nfs[0].n, scratch.pop()
        blocks.w = _rows("controller initial_state", [c.initial_state() for c in inner],
                         "state size")
        if blocks.w.shape[1] != n_w:
            raise ConfigError(f"controller: initial_state() has {blocks.w.shape[1]} values, "
                              f"n_states says {n_w}")
        blocks.n_view = nx if loop.wrap >= 0 else 0
    if loop.has_sensor:
        blocks.p_sens = [_rows("sensor", [m.packed(dt=dt, n_states=nx) for m in loop.sensors],
                               "parameter layout")]
        blocks.d_sens = [_rows("sensor", [m.initial_discrete(n_states=nx)
                                          for m in loop.sensors], "discrete state size")]
        if blocks.d_sens[0].shape[1] < nx:
            raise ConfigError(f"sensor: its discrete state must start with the measured state "
                              f"({nx} values), got {blocks.d_sens[0].shape[1]}")
    for o, a in zip(loop.obs, blocks.acc, strict=True):
        if a.shape[1] != o.n_acc(loop.ctx):
            raise ConfigError(f"observer {type(o).__name__}: initial() has {a.shape[1]} values, "
                              f"n_acc says {o.n_acc(loop.ctx)}")
    spec = K.KernelSpec(plant=type(loop.plants[0]).hooks, disturbance=type(loop.dists[0]).hooks,
                        normal_form=type(loop.nfs[0]).hooks if loop.closed else None,
                        controller=type(loop.inner[0]).hooks if loop.closed else None,
                        elements=tuple(type(e).hooks for e in es0),
                        observers=tuple(type(o).hooks for o in loop.obs),
                        sensors=(type(loop.sensors[0]).hooks,) if loop.has_sensor else (),
                        gate=loop.gate, wrap=loop.wrap if loop.closed else -1)
    kern = K.build_kernel(spec)
    LAY, X, P, D, ACC = kern.slots.fill(blocks)
    return _Packed(spec=spec, kernel=kern, LAY=LAY, X=X, D=D, ACC=ACC, P=P,
                   d_bounds=_bounds(blocks.d_sens + blocks.d_elem),
                   acc_bounds=_bounds(blocks.acc))


def _bounds(arrays: list) -> np.ndarray:
    """0 and the cumulative column counts of ``arrays``: where each one's columns start."""
    return np.concatenate([[0], np.cumsum([a.shape[1] for a in arrays])]).astype(int)


# --- stage 3: run ---------------------------------------------------------------------------------
@dataclass
class _Out:
    """What the kernel wrote: the decimated trajectories, the final tables, the meta rows."""

    t: np.ndarray
    X: np.ndarray
    u: np.ndarray
    n_saved: np.ndarray
    META: np.ndarray
    info: dict


def _run(loop: _Loop, pk: _Packed, *, lanes, progress: bool, label: str) -> _Out:
    """Run every step on the path ``lanes`` picks (:func:`engine_width`), in chunks of 0.5 s
    of simulated time where a progress bar is shown; the final state is always saved."""
    B, n_steps, dt, every = loop.B, loop.n_steps, loop.dt, loop.save_every
    X, D, ACC, P, LAY = pk.X, pk.D, pk.ACC, pk.P, pk.LAY
    S = n_steps // every + 3
    out_t, out_X, out_u = np.zeros((B, S)), np.zeros((B, S, X.shape[1])), np.zeros((B, S))
    META = np.zeros((B, K.N_META))

    def run_scalar(Xs, Ds, As, Ps, k0, k1, ot, oX, ou, meta):
        K.run_blocks(pk.kernel.run_batch, (Xs, Ds, As, Ps, LAY, k0, k1, dt, every, ot, oX,
                                           ou, meta), len(Xs))

    width = engine_width(lanes, B)
    if width > 1:
        state = (X.copy(), D.copy(), ACC.copy())  # the start, for a rerun on the scalar path
        lk = K.build_lane_kernel(pk.spec, width)
        blk = lk.width  # runs per block: BLOCK_VECTORS vectors of width runs
        n_blk = -(-B // blk)
        XL, DL, ACCL, PL = (_to_lanes(A, blk, n_blk) for A in (X, D, ACC, P))
        NU = np.zeros((n_blk, 1))
        run_lanes = lk.run_lanes if K.LANE_RUNNER is None else K.LANE_RUNNER(lk)

        def step_batch(k0, k1):
            K.run_blocks(run_lanes, (XL, DL, ACCL, PL, LAY, k0, k1, dt, every, out_t, out_X,
                                     out_u, META, NU, B), n_blk)
    else:
        def step_batch(k0, k1):
            run_scalar(X, D, ACC, P, k0, k1, out_t, out_X, out_u, META)

    _steps_in_chunks(step_batch, META, n_steps, dt, progress, label)
    info = {"kernel": pk.kernel.key, "kernel_path": str(pk.kernel.path), "lanes": width}
    if width > 1:
        for A, AL in ((X, XL), (D, DL), (ACC, ACCL)):
            A[:] = _from_lanes(AL, B)
        redo = np.flatnonzero(np.repeat(NU[:, 0] != 0.0, blk)[:B])
        if redo.size:  # a block whose runs differ in a loop bound: the scalar path, from 0
            Xs, Ds, As = (a[redo] for a in state)  # fancy indexing: contiguous copies
            o_t, o_X, o_u, meta = (np.zeros_like(a[redo]) for a in (out_t, out_X, out_u, META))
            run_scalar(Xs, Ds, As, P[redo], 0, n_steps, o_t, o_X, o_u, meta)
            X[redo], D[redo], ACC[redo] = Xs, Ds, As
            out_t[redo], out_X[redo], out_u[redo], META[redo] = o_t, o_X, o_u, meta
        info.update({"lane_kernel": lk.key, "lane_kernel_path": str(lk.path),
                     "lane_fallbacks": list(lk.fallbacks), "scalar_reruns": int(redo.size)})
    n_saved = META[:, K.META_N_SAVED].astype(np.int64)
    t_end = n_steps * dt
    for b in range(B):  # the final state is always the last sample
        if META[b, K.META_STATUS] == 0 and out_t[b, n_saved[b] - 1] < t_end - 0.5 * dt:
            out_t[b, n_saved[b]] = t_end
            out_X[b, n_saved[b]] = X[b]
            out_u[b, n_saved[b]] = META[b, K.META_U_PREV]
            n_saved[b] += 1
    return _Out(t=out_t, X=out_X, u=out_u, n_saved=n_saved, META=META, info=info)


def _steps_in_chunks(step_batch, META, n_steps: int, dt: float, progress: bool,
                     label: str) -> None:
    """``step_batch(k0, k1)`` until ``n_steps`` or every run has stopped; with ``progress``
    in chunks of 0.5 s of simulated time behind a progress bar on stderr."""
    chunk = max(1, min(n_steps, int(round(0.5 / dt)))) if progress else n_steps
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_steps, unit="step", unit_scale=True, file=sys.stderr, desc=label,
                   leave=False)
    k = 0
    while k < n_steps:
        k_next = min(n_steps, k + chunk)
        step_batch(k, k_next)
        if bar is not None:
            bar.update(k_next - k)
        k = k_next
        if np.all(META[:, K.META_STATUS] != 0):
            break
    if bar is not None:
        bar.close()


# --- stage 4: the table ---------------------------------------------------------------------------
def _tabulate(loop: _Loop, pk: _Packed, out: _Out, *, seeds, labels) -> RunTable:
    B = loop.B
    seeds_l = _broadcast("seeds", _as_list(seeds), B)
    label_cols = {name: _broadcast(name, _as_list(v), B)
                  for name, v in (labels or {}).items() if name != "label"}
    shared: dict[int, dict] = {}  # one configuration dict per distinct part object

    def cfg(obj, make):
        if id(obj) not in shared:
            shared[id(obj)] = make(obj)
        return shared[id(obj)]

    rows = [_row(loop, pk, out, b, seeds_l[b], {k: v[b] for k, v in label_cols.items()})
            for b in range(B)]
    configs = [_config(loop, b, seeds_l[b], cfg, out.info["lanes"]) for b in range(B)]
    p0 = loop.plants[0]
    return RunTable(rows, configs, trajectories=(out.t, out.X, out.u, out.n_saved, loop.nx),
                    normal_forms=loop.nfs, state_names=loop.ctx.state_names,
                    state_units=tuple(p0.state_units), input_unit=p0.input_unit,
                    info=out.info)


def _reason(loop: _Loop, b: int, status: int) -> str:
    if status == STATUS_DOMAIN:
        return loop.nfs[b].domain_description()
    if status == STATUS_NONFINITE:
        return "non-finite state"
    return loop.inner[b].check_reasons().get(status, f"controller check {status}")


def _row(loop: _Loop, pk: _Packed, out: _Out, b: int, seed, labels: dict) -> dict:
    """Run b's row: who ran, how it ended, every observer's and element's columns."""
    status = int(out.META[b, K.META_STATUS])
    diverged = status not in (0, STATUS_STOPPED)
    t_reached = float(out.t[b, out.n_saved[b] - 1])
    t_end = loop.n_steps * loop.dt
    info = RunInfo(dt=loop.dt, t_end=t_end, t_reached=t_reached, diverged=diverged,
                   stopped_early=status == STATUS_STOPPED, state_names=loop.ctx.state_names,
                   position_indices=loop.ctx.position_indices)
    plant = loop.plants[b]
    row = {"run_id": b, "seed": seed, "plant": getattr(plant.params, "name", type(plant).__name__),
           "controller": loop.inner[b].name if loop.closed else None}
    row.update(labels)
    row.update({"diverged": diverged,
                "divergence_time_s": float(out.META[b, K.META_DIV_TIME]) if diverged else np.nan,
                "divergence_reason": _reason(loop, b, status) if diverged else None})
    a = pk.acc_bounds
    for i, o in enumerate(loop.obs):
        row.update(o.columns(pk.ACC[b, a[i]:a[i + 1]], info))
    d = pk.d_bounds
    first = 1 if loop.has_sensor else 0  # D holds the sensor's state first
    for i, e in enumerate(loop.elems[b]):  # an element may report its own columns
        if hasattr(e, "columns"):
            row.update(e.columns(pk.D[b, d[first + i]:d[first + i + 1]]))
    if loop.closed:
        nx = loop.nx
        fm = loop.inner[b].final_metrics(pk.X[b, nx:nx + loop.n_w])
        row.update({k: (np.nan if diverged else v) for k, v in fm.items()})
    row.update({"dt": loop.dt, "t_final": t_end, "t_reached": t_reached})
    return row


def _config(loop: _Loop, b: int, seed, cfg, width: int) -> dict:
    """Run b's configuration: every part's ``to_dict`` (shared between runs that share the
    part), the start, the step and the path; what :mod:`underact.simulation.table` saves."""
    closed = loop.closed
    return {
        "version": __version__,
        "plant": cfg(loop.plants[b], lambda p: p.to_dict()),
        "controller": None if not closed else cfg(loop.inner[b], lambda c: {
            **c.to_dict(), "nominal_plant": c.nominal_plant.to_dict()}),
        "elements": [cfg(e, lambda e: e.to_dict()) for e in loop.elems[b]],
        "sensor": None if not loop.has_sensor else cfg(loop.sensors[b], lambda m: m.to_dict()),
        "disturbance": cfg(loop.dists[b], lambda d: d.to_dict()),
        "observers": cfg(loop.obs, lambda o: [x.to_dict() for x in o]),
        "x0": np.asarray(loop.x0[b]).tolist(),
        "t_final": loop.n_steps * loop.dt, "dt": loop.dt,
        "save_every": loop.save_every if loop.keep else None,
        "seed": seed,
        "n_controller_states": loop.n_w,
        "lanes": width,  # the path (1: scalar); the same path repeats a run bit for bit
    }


_SAID: set = set()


def engine_width(lanes, B: int) -> int:
    """The path a batch of B runs takes for ``lanes`` (None: automatic): runs per vector, 1
    being the scalar path; a ConfigError where ``lanes`` cannot run here."""
    from .lanes import LANE_WIDTHS, lane_support

    if lanes is not None and (isinstance(lanes, bool) or lanes not in LANE_WIDTHS):
        raise ConfigError(f"lanes: must be None (automatic), 1 (scalar), 4 or 8, got {lanes!r}")
    if lanes == 1:
        return 1
    support = lane_support()
    if support.error:
        raise ConfigError(support.error)
    if not support.available:
        if lanes is not None:
            raise ConfigError(f"lanes: {lanes} runs per vector is not available here: "
                              f"{support.reason}")
        if support.reason not in _SAID and not support.asked:
            _SAID.add(support.reason)
            import warnings

            warnings.warn(f"underact: the scalar path runs every simulation here: "
                          f"{support.reason}", RuntimeWarning, stacklevel=3)
        return 1
    if lanes is None:  # one full vector at least: fewer runs are faster on the scalar path's
        return support.width if B >= support.width else 1  # threads
    if lanes not in support.widths:
        raise ConfigError(f"lanes: {lanes} runs per vector is not available here (this CPU "
                          f"runs {', '.join(map(str, support.widths))})")
    return lanes


def _to_lanes(A: np.ndarray, width: int, n_blk: int) -> np.ndarray:
    """(B, n) per-run rows as (blocks, n, width) lane arrays; the last block is padded with
    copies of the last run (its lanes are never active)."""
    B, n = A.shape
    pad = n_blk * width - B
    if pad:
        A = np.concatenate([A, np.repeat(A[-1:], pad, axis=0)])
    return np.ascontiguousarray(A.reshape(n_blk, width, n).transpose(0, 2, 1))


def _from_lanes(AL: np.ndarray, B: int) -> np.ndarray:
    n_blk, n, width = AL.shape
    return AL.transpose(0, 2, 1).reshape(n_blk * width, n)[:B]

