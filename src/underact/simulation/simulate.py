"""One entry point for closed-loop simulation: :func:`simulate` over a batch of runs.

A single run is a batch of one. Inputs broadcast: one plant, controller, initial state or
disturbance serves every run, or give one per run. Every run of a batch shares the part
*types* (one compiled kernel, :mod:`underact.simulation.kernel`); their parameters, initial
states and designs may differ.
"""

from __future__ import annotations

import json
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


def _per_run(name: str, value, B: int | None, *, is_list) -> list | None:
    """``value`` as a list of B (one for all, or one per run); None when B is still open."""
    if is_list(value):
        vals = list(value)
        if B is not None and len(vals) not in (1, B):
            raise ConfigError(f"{name}: expected one or {B} values, got {len(vals)}")
        return vals
    return [value]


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
    if x0 is None:
        raise ConfigError("x0: give the initial state")

    def is_seq(v):
        return isinstance(v, (list, tuple))

    plants = _per_run("plant", plant, None, is_list=is_seq)
    ctrls = _per_run("controller", controller, None, is_list=is_seq)
    dists = _per_run("disturbance", disturbance, None, is_list=is_seq)
    try:
        x0 = np.asarray(x0, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError("x0: expected numbers") from None
    per_run_elements = isinstance(elements, list) and bool(elements) and all(
        isinstance(e, (list, tuple)) for e in elements)
    sizes = {len(plants), len(ctrls), len(dists), 1 if x0.ndim == 1 else x0.shape[0],
             len(elements) if per_run_elements else 1}
    B = max(sizes)
    plants = [plant_for(p) for p in _broadcast("plant", plants, B)]
    plant_cls = _same_type("plant", plants)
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
    ctrls = _broadcast("controller", ctrls, B)
    dists = [SineDisturbance() if d is None else d for d in _broadcast("disturbance", dists, B)]
    _same_type("disturbance", dists)

    closed = ctrls[0] is not None
    if any((c is None) != (not closed) for c in ctrls):
        raise ConfigError("controller: a batch cannot mix runs with and without a controller")
    run_elems = ([tuple(e) for e in _broadcast("elements", elements, B)] if per_run_elements
                 else [tuple(elements)] * B)
    elems_per_run = []
    inner = []
    for c, extra in zip(ctrls, run_elems, strict=True):
        base, own = unwrap(c) if closed else (None, ())
        inner.append(base)
        elems_per_run.append(tuple(own) + extra)
    e_types = {tuple(type(e) for e in es) for es in elems_per_run}
    if len(e_types) != 1:
        raise ConfigError("elements: every run of a batch must have the same loop elements "
                          "(types and order)")
    n_elem = len(elems_per_run[0])
    sensors = _broadcast("sensor", list(sensor) if is_seq(sensor) else [sensor], B)
    if any((m is None) != (sensors[0] is None) for m in sensors):
        raise ConfigError("sensor: a batch cannot mix runs with and without a sensor")
    has_sensor = sensors[0] is not None
    if has_sensor:
        if not closed:
            raise ConfigError("sensor: a sensor needs a controller (it feeds the controller)")
        _same_type("sensor", sensors)
    p0 = plants[0]
    gates = [i for i, e in enumerate(elems_per_run[0]) if getattr(e, "gates_controller", False)]
    if len(gates) > 1:
        raise ConfigError("elements: at most one element may switch the controller on and off")
    gate = gates[0] if gates else -1
    if gate >= 0 and elems_per_run[0][gate].n_continuous:
        raise ConfigError("elements: a switching element cannot have continuous state")
    # a gating element that catches at every upright: the controller, the domain checks and
    # the observers see that angle wrapped to [-pi, pi]
    wrap = int(getattr(elems_per_run[0][gate], "wraps_angle", -1)) if gate >= 0 else -1
    ctx = ObserverContext(dt=dt, t_final=n_steps * dt, state_names=tuple(p0.state_names),
                          position_indices=tuple(p0.position_indices),
                          periodic_indices=(wrap,) if wrap >= 0 else ())
    obs = tuple(observers) if observers is not None else default_observers(
        settle_tol=settle_tol, settle_hold=settle_hold, residual_window=residual_window,
        stop_on_settle=stop_on_settle)
    nfs = [None] * B
    if closed:
        _same_type("controller", inner)
        check_part_class(inner[0], "controller")
        nfs = [c.normal_form for c in inner]
        _same_type("normal form", nfs)
        for b, nf in enumerate(nfs):
            if gate < 0 and not bool(nf.in_domain(x0[b])):
                nf.check_domain(x0[b], "x0" if B == 1 else f"x0 (run {b})")
                raise NormalFormError(f"x0: run {b} is outside the normal form's domain")
        n_w = {c.n_states for c in inner}
        if len(n_w) != 1:
            raise ConfigError("controller: every run of a batch must have the same state size")
    n_w = inner[0].n_states if closed else 0

    # --- pack ---------------------------------------------------------------------------------
    def rows_of(parts_per_run, pack):
        return [pack(p) for p in parts_per_run]

    pp = _equal_sizes("plant", rows_of(plants, lambda p: p.packed()), "parameter layout")
    pd_ = _equal_sizes("disturbance", rows_of(dists, lambda d: d.packed()), "parameter layout")
    if closed:
        pn = _equal_sizes("normal form", rows_of(nfs, lambda n: n.packed()), "parameter layout")
        pc = _equal_sizes("controller", rows_of(inner, lambda c: c.packed()),
                          "parameter layout (e.g. the same number of RBF centres)")
        scratch = {c.scratch_size() for c in inner}
        if len(scratch) != 1:
            raise ConfigError("controller: every run of a batch must need the same scratch size")
        n_scratch = scratch.pop()
        nz = nfs[0].n
        W0 = _equal_sizes("controller initial_state",
                          [np.asarray(c.initial_state(), float) for c in inner], "state size")
        if W0.shape[1] != n_w:
            raise ConfigError(f"controller: initial_state() has {W0.shape[1]} values, "
                              f"n_states says {n_w}")
    else:
        pn = pc = np.zeros((B, 0))
        n_scratch = nz = 0
        W0 = np.zeros((B, 0))
    pe = [_equal_sizes(f"element {i}", [np.asarray(es[i].packed(dt=dt), float)
                                        for es in elems_per_run], "parameter layout")
          for i in range(n_elem)]
    de = [_equal_sizes(f"element {i}", [np.asarray(es[i].initial_discrete(), float)
                                        for es in elems_per_run], "discrete state size")
          for i in range(n_elem)]
    ce = [np.zeros((B, elems_per_run[0][i].n_continuous)) for i in range(n_elem)]
    if has_sensor:
        ps = [_equal_sizes("sensor", [np.asarray(m.packed(dt=dt, n_states=nx), float)
                                      for m in sensors], "parameter layout")]
        ds = [_equal_sizes("sensor", [np.asarray(m.initial_discrete(n_states=nx), float)
                                      for m in sensors], "discrete state size")]
        if ds[0].shape[1] < nx:
            raise ConfigError(f"sensor: its discrete state must start with the measured state "
                              f"({nx} values), got {ds[0].shape[1]}")
    else:
        ps, ds = [], []
    po = [np.tile(np.asarray(o.packed(ctx), float), (B, 1)) for o in obs]
    ao = [np.tile(np.asarray(o.initial(ctx), float), (B, 1)) for o in obs]
    for o, a in zip(obs, ao, strict=True):
        if a.shape[1] != o.n_acc(ctx):
            raise ConfigError(f"observer {type(o).__name__}: initial() has {a.shape[1]} values, "
                              f"n_acc says {o.n_acc(ctx)}")

    spec = K.KernelSpec(plant=plant_cls.hooks, disturbance=type(dists[0]).hooks,
                        normal_form=type(nfs[0]).hooks if closed else None,
                        controller=type(inner[0]).hooks if closed else None,
                        elements=tuple(type(e).hooks for e in elems_per_run[0]),
                        observers=tuple(type(o).hooks for o in obs),
                        sensors=(type(sensors[0]).hooks,) if has_sensor else (), gate=gate,
                        wrap=wrap if closed else -1)
    kern = K.build_kernel(spec)
    s = kern.slots
    LAY = np.zeros(s.size, dtype=np.int64)
    LAY[s.x_end] = nx
    LAY[s.w_end] = nx + n_w
    pos = nx + n_w
    for i in range(n_elem):
        pos += ce[i].shape[1]
        LAY[s.c_end[i]] = pos
    pos = 0
    for slot, arr in ((s.p_plant, pp), (s.p_dist, pd_), (s.p_nf, pn), (s.p_ctrl, pc)):
        pos += arr.shape[1]
        LAY[slot] = pos
    for slot, arr in zip(s.p_sens + s.p_elem + s.p_obs, ps + pe + po, strict=True):
        pos += arr.shape[1]
        LAY[slot] = pos
    pos = 0
    for slot, arr in zip(s.ds_end + s.d_end, ds + de, strict=True):
        pos += arr.shape[1]
        LAY[slot] = pos
    pos = 0
    for slot, arr in zip(s.a_end, ao, strict=True):
        pos += arr.shape[1]
        LAY[slot] = pos
    LAY[s.nz] = nz
    LAY[s.n_scratch] = nz + n_scratch
    LAY[s.n_view] = nz + n_scratch + (nx if closed and wrap >= 0 else 0)

    P = np.ascontiguousarray(np.concatenate([pp, pd_, pn, pc] + ps + pe + po, axis=1))
    X = np.ascontiguousarray(np.concatenate([np.stack(x0), W0] + ce, axis=1))
    D = np.ascontiguousarray(np.concatenate(ds + de, axis=1) if ds + de else np.zeros((B, 0)))
    ACC = np.ascontiguousarray(np.concatenate(ao, axis=1) if ao else np.zeros((B, 0)))
    S = n_steps // save_every + 3
    out_t = np.zeros((B, S))
    out_X = np.zeros((B, S, X.shape[1]))
    out_u = np.zeros((B, S))
    META = np.zeros((B, K.N_META))

    def run_scalar(Xs, Ds, As, Ps, k0, k1, ot, oX, ou, meta):
        K.run_blocks(kern.run_batch, (Xs, Ds, As, Ps, LAY, k0, k1, dt, int(save_every), ot, oX,
                                      ou, meta), len(Xs))

    width = engine_width(lanes, B)
    if width > 1:
        state = (X.copy(), D.copy(), ACC.copy())  # the start, for a rerun on the scalar path
        lk = K.build_lane_kernel(spec, width)
        n_blk = -(-B // width)
        XL, DL, ACCL, PL = (_to_lanes(A, width, n_blk) for A in (X, D, ACC, P))
        NU = np.zeros((n_blk, 1))

        run_lanes = lk.run_lanes if K.LANE_RUNNER is None else K.LANE_RUNNER(lk)

        def step_batch(k0, k1):
            args = (XL, DL, ACCL, PL, LAY, k0, k1, dt, int(save_every), out_t, out_X, out_u,
                    META, NU, B)
            K.run_blocks(run_lanes, args, n_blk)
    else:
        def step_batch(k0, k1):
            run_scalar(X, D, ACC, P, k0, k1, out_t, out_X, out_u, META)

    chunk = max(1, min(n_steps, int(round(0.5 / dt)))) if progress else n_steps
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_steps, unit="step", unit_scale=True, file=sys.stderr,
                   desc=(labels or {}).get("label", "simulate") if isinstance(labels, dict)
                   else "simulate", leave=False)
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
    lane_info = {"lanes": width}
    if width > 1:
        for A, AL in ((X, XL), (D, DL), (ACC, ACCL)):
            A[:] = _from_lanes(AL, B)
        redo = np.flatnonzero(np.repeat(NU[:, 0] != 0.0, width)[:B])
        if redo.size:  # a block whose runs differ in a loop bound: the scalar path, from 0
            Xs, Ds, As = (a[redo] for a in state)  # fancy indexing: contiguous copies
            o_t, o_X, o_u, meta = (np.zeros_like(a[redo]) for a in (out_t, out_X, out_u, META))
            run_scalar(Xs, Ds, As, P[redo], 0, n_steps, o_t, o_X, o_u, meta)
            X[redo], D[redo], ACC[redo] = Xs, Ds, As
            out_t[redo], out_X[redo], out_u[redo], META[redo] = o_t, o_X, o_u, meta
        lane_info.update({"lane_kernel": lk.key, "lane_kernel_path": str(lk.path),
                          "lane_fallbacks": list(lk.fallbacks), "scalar_reruns": int(redo.size)})
    n_saved = META[:, K.META_N_SAVED].astype(np.int64)
    t_end = n_steps * dt
    for b in range(B):  # the final state is always the last sample
        if META[b, K.META_STATUS] == 0 and out_t[b, n_saved[b] - 1] < t_end - 0.5 * dt:
            out_t[b, n_saved[b]] = t_end
            out_X[b, n_saved[b]] = X[b]
            out_u[b, n_saved[b]] = META[b, K.META_U_PREV]
            n_saved[b] += 1

    # --- the table ----------------------------------------------------------------------------
    seeds_l = _broadcast("seeds", list(seeds) if is_seq(seeds) else [seeds], B)
    label_cols = {}
    for name, v in (labels or {}).items():
        if name == "label":
            continue
        label_cols[name] = _broadcast(name, list(v) if is_seq(v) else [v], B)
    rows, configs = [], []
    shared: dict[int, dict] = {}  # one configuration dict per distinct part object

    def cfg(obj, make):
        key = id(obj)
        if key not in shared:
            shared[key] = make(obj)
        return shared[key]

    a_bounds = np.concatenate([[0], np.cumsum([a.shape[1] for a in ao])]).astype(int)
    for b in range(B):
        status = int(META[b, K.META_STATUS])
        diverged = status not in (0, STATUS_STOPPED)
        t_reached = float(out_t[b, n_saved[b] - 1])
        reason = None
        if diverged:
            if status == STATUS_DOMAIN:
                reason = nfs[b].domain_description()
            elif status == STATUS_NONFINITE:
                reason = "non-finite state"
            else:
                reason = inner[b].check_reasons().get(status, f"controller check {status}")
        info = RunInfo(dt=dt, t_end=t_end, t_reached=t_reached, diverged=diverged,
                       stopped_early=status == STATUS_STOPPED,
                       state_names=ctx.state_names, position_indices=ctx.position_indices)
        row = {"run_id": b, "seed": seeds_l[b],
               "plant": getattr(plants[b].params, "name", type(plants[b]).__name__),
               "controller": inner[b].name if closed else None}
        row.update({k: v[b] for k, v in label_cols.items()})
        row.update({"diverged": diverged,
                    "divergence_time_s": float(META[b, K.META_DIV_TIME]) if diverged else np.nan,
                    "divergence_reason": reason})
        for i, o in enumerate(obs):
            row.update(o.columns(ACC[b, a_bounds[i]:a_bounds[i + 1]], info))
        d_lo = ds[0].shape[1] if ds else 0
        for i, e in enumerate(elems_per_run[b]):  # an element may report its own columns
            d_hi = d_lo + de[i].shape[1]
            if hasattr(e, "columns"):
                row.update(e.columns(D[b, d_lo:d_hi]))
            d_lo = d_hi
        if closed:
            fm = inner[b].final_metrics(X[b, nx:nx + n_w])
            row.update({k: (np.nan if diverged else v) for k, v in fm.items()})
        row.update({"dt": dt, "t_final": t_end, "t_reached": t_reached})
        rows.append(row)
        configs.append({
            "version": __version__,
            "plant": cfg(plants[b], lambda p: p.to_dict()),
            "controller": None if not closed else cfg(inner[b], lambda c: {
                **c.to_dict(), "nominal_plant": c.nominal_plant.to_dict()}),
            "elements": [cfg(e, lambda e: e.to_dict()) for e in elems_per_run[b]],
            "sensor": None if not has_sensor else cfg(sensors[b], lambda m: m.to_dict()),
            "disturbance": cfg(dists[b], lambda d: d.to_dict()),
            "observers": cfg(obs, lambda o: [x.to_dict() for x in o]),
            "x0": np.asarray(x0[b]).tolist(),
            "t_final": t_end, "dt": dt,
            "save_every": int(save_every) if keep else None,
            "seed": seeds_l[b],
            "n_controller_states": n_w,
            "lanes": width,  # the path (1: scalar); the same path repeats a run bit for bit
        })
    return RunTable(rows, configs, trajectories=(out_t, out_X, out_u, n_saved, nx),
                    normal_forms=nfs, state_names=ctx.state_names,
                    state_units=tuple(p0.state_units), input_unit=p0.input_unit,
                    info={"kernel": kern.key, "kernel_path": str(kern.path), **lane_info})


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


def config_json(cfg: dict) -> str:
    return json.dumps(cfg, indent=2)
