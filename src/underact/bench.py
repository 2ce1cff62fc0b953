"""Benchmark of the compiled engine against what a user would use instead.

The alternatives: the yardstick (:mod:`underact.yardstick`, the same loop as plain numba,
what a user writes instead of installing underact), a vectorised numpy RK4, SciPy's
``solve_ivp`` and python-control. The Gymnasium environments are timed too
(:func:`env_rates`).

The closed loop is fixed so that figures stay comparable: qube-servo-2, the ``paper-1``
initial state, plant parameters random within +-20 % (seeded), the repaired design with a
fixed (``tuned-nominal``) and the 3^4 = 81-node RBF (86 states), no early exit on
settling. Every method runs in the same process and the same call; the alternatives run on
a wall-time cap and report the simulated time they reached. Rates are RK4-equivalent
step·runs per second: ``runs * simulated_time / dt / wall``.

The engine runs twice, side by side: on its lane path (SIMD, W runs per vector) and on its
scalar path (``lanes=1``), each compiled cold into a fresh cache directory and then loaded
from that cache by a fresh process. The machine's limit is measured too: the FP64 peak of
the cores used (vector FMA chains), and the fraction of it the engine reaches, from the
floating-point operations of one step counted by running the lane kernel's generated code
as Python (:mod:`underact.simulation.opcount`).
"""

from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass

import numpy as np

from .controllers.finite_time import FiniteTimeController
from .controllers.presets import preset_design
from .normal_forms.shape_variable import _normal_coordinates_sc
from .plants.rotary_pendulum import _accelerations
from .registry import plant_entry, random_plants
from .simulation.reference import ReferenceFiniteTime
from .simulation.simulate import simulate

__all__ = ["run_benchmark", "MethodResult", "numpy_batch_rk4", "format_report", "env_rates"]


@dataclass
class MethodResult:
    """One method's timing: wall time and simulated time (s), the rate in RK4-equivalent
    step·runs per second, that rate relative to the engine's batch, the number of runs and a
    note."""

    name: str
    wall_s: float
    simulated_s: float
    step_runs_per_s: float
    ratio_to_engine: float | None = None
    runs: int = 1
    note: str = ""


class _WallCap(Exception):
    pass


def _setup(runs: int, seed: int):
    entry = plant_entry("qube-servo-2")
    nominal = entry.params()
    # the fixed benchmark loop: the repaired design with a not adapted (86 states), the same
    # loop in every release; benchmarks/estimator_cost.py times the default's estimator
    ctrl = FiniteTimeController(preset_design("tuned-nominal", entry), nominal, warn=False)
    plants = random_plants(nominal, runs, spread=0.2, seed=seed)
    x0 = np.tile(np.asarray(entry.scenario("paper-1").x0, float), (runs, 1))
    return nominal, ctrl, plants, x0


def _batched_rhs(plants, ctrl):
    """Vectorised numpy closed loop over a batch of plants: what a user writes by hand."""
    P = np.stack([p.as_array() for p in plants])  # (B, 9)
    cols = [P[:, i] for i in range(9)]

    a = ctrl.nominal.a
    law = ReferenceFiniteTime.of(ctrl)

    def f(t, X, rows=slice(None)):
        x, th = X[:, :4], X[:, 4:]
        # unchecked eq. (7): rows that left |phi| < pi/2 are frozen by the caller
        z = np.stack(_normal_coordinates_sc(x[:, 0], x[:, 1], np.sin(x[:, 2]), np.cos(x[:, 2]),
                                            x[:, 2], x[:, 3], a), axis=1)
        u, dth = law.law(z, th)
        thdd, phdd = _accelerations(x[:, 1], x[:, 2], x[:, 3], u, 0.0, *(c[rows] for c in cols))
        dx = np.stack([x[:, 1], thdd, x[:, 3], phdd], axis=1)
        return np.concatenate([dx, dth], axis=1)

    return f


def numpy_batch_rk4(plants, ctrl, x0, *, t_final: float, dt: float, wall_cap: float):
    """Plain numpy RK4 of the batch; stops at the wall cap. Returns (simulated_s, wall_s, X).

    A run whose state leaves |phi| < pi/2 or stops being finite is frozen there (the
    engine stops it the same way); the others go on.
    """
    f = _batched_rhs(plants, ctrl)
    X = np.concatenate([x0, np.zeros((len(plants), ctrl.n_states))], axis=1)
    alive = np.ones(len(plants), dtype=bool)
    n = int(round(t_final / dt))
    t0 = time.perf_counter()
    k = 0
    with np.errstate(all="ignore"):
        while k < n and time.perf_counter() - t0 < wall_cap and alive.any():
            t = k * dt
            rows = alive if not alive.all() else slice(None)
            Xa = X[rows]
            k1 = f(t, Xa, rows)
            k2 = f(t + dt / 2, Xa + dt / 2 * k1, rows)
            k3 = f(t + dt / 2, Xa + dt / 2 * k2, rows)
            k4 = f(t + dt, Xa + dt * k3, rows)
            new = Xa + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            ok = np.all(np.isfinite(new), axis=1) & (np.abs(new[:, 2]) < np.pi / 2)
            idx = np.flatnonzero(alive)
            X[idx[ok]] = new[ok]
            alive[idx[~ok]] = False
            k += 1
    return k * dt, time.perf_counter() - t0, X


def _capped_single(plant, ctrl, x0, *, t_final: float, wall_cap: float, solver):
    """Run ``solver(f, X0)`` on one closed loop until done or the wall cap; (simulated, wall)."""
    f_batch = _batched_rhs([plant], ctrl)
    reached = [0.0]
    t0 = time.perf_counter()

    def f(t, X):
        if time.perf_counter() - t0 > wall_cap:
            raise _WallCap
        reached[0] = max(reached[0], float(t))
        return f_batch(t, X[None, :])[0]

    X0 = np.concatenate([x0, np.zeros(ctrl.n_states)])
    try:
        solver(f, X0)
        reached[0] = t_final
    except _WallCap:
        pass
    return reached[0], time.perf_counter() - t0


def _solve_ivp(method: str, t_final: float):
    from scipy.integrate import solve_ivp

    def solver(f, X0):
        sol = solve_ivp(f, (0.0, t_final), X0, method=method, rtol=1e-8, atol=1e-10)
        if not sol.success:
            raise RuntimeError(sol.message)

    return solver


def _python_control(t_final: float, dt: float):
    import control as ct

    def solver(f, X0):
        sys_ = ct.nlsys(lambda t, x, u, params: f(t, x), None, inputs=0, states=len(X0),
                        outputs=0, name="closed_loop")
        T = np.linspace(0.0, t_final, int(round(t_final / (100 * dt))) + 1)
        ct.input_output_response(sys_, T, 0, X0, solve_ivp_method="RK45",
                                 solve_ivp_kwargs={"rtol": 1e-8, "atol": 1e-10})

    return solver


def _memory_10k(steps: int = 10) -> float:
    """Peak memory (MiB) that a 10 000-run batch without trajectories allocates.

    Measured with tracemalloc, which sees every numpy array; the kernels' own work buffers
    (a few kB per run, one run per thread at a time) are not included.
    """
    import tracemalloc

    _, ctrl, plants, x0 = _setup(10_000, 0)
    tracemalloc.start()
    tracemalloc.reset_peak()
    simulate(plants, ctrl, x0, t_final=steps * 1e-4, dt=1e-4)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 2**20


_LOAD_PROBE = """
import json, sys, time
t0 = time.perf_counter()
from underact.bench import _setup
from underact.simulation.simulate import simulate
_, ctrl, plants, x0 = _setup({n}, 0)
t1 = time.perf_counter()
simulate(plants, ctrl, x0, t_final={dt!r}, dt={dt!r}, lanes={lanes})
print(json.dumps({{"import_s": t1 - t0, "first_call_s": time.perf_counter() - t1}}))
"""


def _cache_load(lanes: int, width: int, dt: float) -> float | None:
    """Seconds a fresh process takes for its first call of the cached kernel of a path."""
    code = _LOAD_PROBE.format(n=max(width, 1), dt=dt, lanes=lanes)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env=os.environ.copy(), timeout=600)
    if r.returncode != 0:
        return None
    return float(json.loads(r.stdout.strip().splitlines()[-1])["first_call_s"])


def _engine(name, plants, ctrl, x0, *, t_final, dt, lanes, log):
    log(f"{name}: {len(plants)} runs x {t_final:g} s ...")
    cpu0 = _cpu_times()
    t0 = time.perf_counter()
    batch = simulate(plants, ctrl, x0, t_final=t_final, dt=dt, lanes=lanes)
    wall = time.perf_counter() - t0
    steal = _steal_percent(cpu0, _cpu_times())
    steps = float(np.sum(np.round(batch["t_reached"] / dt)))
    log(f"  {wall:.2f} s, {steps / wall:.3g} step·runs/s")
    return batch, MethodResult(name, wall, t_final, steps / wall, runs=len(plants),
                               note=f"{int(batch['diverged'].sum())} of {len(plants)} runs "
                                    f"diverged"), steal


def _yardstick(plants, ctrl, x0, *, t_final, dt, engine, log) -> MethodResult:
    """The plain numba loop of :mod:`underact.yardstick` on the same batch: compiled on a
    short run first (its compile is not timed, as the engine's is not), then timed; its
    stopped runs are compared with the engine's diverged ones, run by run."""
    from .yardstick import yardstick_batch

    k = min(len(plants), 4)
    t0 = time.perf_counter()
    yardstick_batch(plants[:k], ctrl, x0[:k], t_final=dt, dt=dt)
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    _, steps = yardstick_batch(plants, ctrl, x0, t_final=t_final, dt=dt)
    wall = time.perf_counter() - t0
    n = int(round(t_final / dt))
    same = bool(np.array_equal(steps < n, np.asarray(engine["diverged"], bool)))
    log(f"  {wall:.2f} s, {steps.sum() / wall:.3g} step·runs/s (compile {compile_s:.1f} s)")
    return MethodResult("yardstick", wall, t_final, float(steps.sum()) / wall,
                        runs=len(plants),
                        note=f"plain numba, prange; {int((steps < n).sum())} stopped, "
                             f"{'the' if same else 'NOT the'} engine's diverged runs; "
                             f"compile {compile_s:.0f} s")


BENCH_ENVS = ("underact/RotaryPendulum-v0", "underact/CartPole-v0")  # the balance tasks timed


def _path(width: int) -> str:
    return "scalar path" if width == 1 else f"{width} lanes"


def env_rates(sizes=(64, 1024), *, seconds: float = 2.0, seed: int = 0, lanes=None,
              log=print) -> list:
    """Env-steps per second of ``gymnasium.make_vec`` on the balance environments, as a
    reinforcement-learning user runs them: ``num_envs`` in ``sizes``, random actions (seeded,
    uniform over the action space), autoreset included, for about ``seconds`` each after one
    warm-up step (the compile). An env-step is one control period (1/500 s by default: 20
    RK4 substeps of dt = 1e-4 s). ``lanes``: the engine path, as the environments take it
    (None: automatic); each row says the path the stepper took (1: scalar). An empty list
    where gymnasium is not installed."""
    try:
        import gymnasium

        from .envs import register_envs
    except ImportError:
        log("environments: gymnasium is not installed (pip install 'underact[envs]')")
        return []
    register_envs()
    rows = []
    for env_id in BENCH_ENVS:
        for n in sizes:
            env = gymnasium.make_vec(env_id, num_envs=int(n),
                                     vectorization_mode="vector_entry_point", lanes=lanes)
            env.reset(seed=seed)
            width = env.unwrapped.batch.engine.width  # the engine path the stepper took
            rng = np.random.default_rng(seed)
            hi = env.single_action_space.high
            env.step(rng.uniform(-hi, hi, size=(n, 1)))
            steps = ended = 0
            t0 = time.perf_counter()
            while steps < 5 or time.perf_counter() - t0 < seconds:
                _, _, term, trunc, _ = env.step(rng.uniform(-hi, hi, size=(n, 1)))
                ended += int(np.sum(term | trunc))
                steps += 1
            wall = time.perf_counter() - t0
            env.close()
            rows.append({"env": env_id, "num_envs": int(n), "steps": steps, "wall_s": wall,
                         "env_steps_per_s": n * steps / wall, "episodes_ended": ended,
                         "lanes": width})
            log(f"  {env_id} x {n}: {n * steps / wall:.3g} env-steps/s ({_path(width)})")
    return rows


def _step_operations(plants, ctrl, x0, dt: float, width: int) -> dict:
    """FLOPs and math calls per run and RK4 step, counted on the lane kernel's code run as
    Python (20 steps of one full block: an operation counts once per lane of the block)."""
    from .simulation.lanes import block_width
    from .simulation.opcount import count_operations

    n = 20
    blk = block_width(width)
    with count_operations() as c:
        simulate(plants[:blk], ctrl, x0[:blk], t_final=n * dt, dt=dt, lanes=width)
    per = blk * n
    return {"flops_per_step": c.flops / per,
            "math_calls_per_step": {k: v / per for k, v in sorted(c.math_calls.items())},
            "note": "counted per run and RK4 step (one FMA = 2 FLOPs; a math call is not "
                    "counted as FLOPs)"}


def run_benchmark(*, runs: int = 1000, t_final: float = 10.0, dt: float = 1e-4,
                  wall_cap: float = 20.0, seed: int = 0, memory: bool = True,
                  lanes: int | None = None, cold: bool = True, envs=(64, 1024),
                  log=print) -> dict:
    """Run every method once, in this process; return the report dict (see ``format_report``).

    ``lanes``: the engine's lane width (None: the widest here; 1: the scalar path only).
    ``cold``: compile into a fresh cache directory (the compile and cache-load times are then
    those of an empty cache), else use the user's cache. ``envs``: the batch sizes of
    :func:`env_rates` (empty: the environments are not timed).
    """
    from .simulation.lanes import lane_support
    from .simulation.simulate import engine_width

    support = lane_support()
    width = engine_width(lanes, max(runs, support.width))  # the lanes even for a few runs
    cache = tempfile.TemporaryDirectory(prefix="underact-bench-") if cold else None
    old_cache = os.environ.get("UNDERACT_CACHE_DIR")
    if cache is not None:
        os.environ["UNDERACT_CACHE_DIR"] = cache.name
    try:
        return _run(runs, t_final, dt, wall_cap, seed, memory, width, support, envs, log)
    finally:
        if cache is not None:
            if old_cache is None:
                os.environ.pop("UNDERACT_CACHE_DIR", None)
            else:
                os.environ["UNDERACT_CACHE_DIR"] = old_cache
            cache.cleanup()


def _run(runs, t_final, dt, wall_cap, seed, memory, width, support, envs, log) -> dict:
    from .simulation.lanes import block_width, fp64_peak

    nominal, ctrl, plants, x0 = _setup(runs, seed)
    paths = [("engine-lanes", width)] if width > 1 else []
    paths.append(("engine-scalar", 1))
    compile_s, load_s = {}, {}
    for name, w in paths:
        log(f"{name}: compiling ...")
        t0 = time.perf_counter()
        simulate(plants[:max(w, 1)], ctrl, x0[:max(w, 1)], t_final=dt, dt=dt, lanes=w)
        compile_s[name] = time.perf_counter() - t0
        load_s[name] = _cache_load(w, w, dt)
    results: list[MethodResult] = []
    steal = {}
    batches = {}
    for name, w in paths:
        batches[name], res, steal[name] = _engine(name, plants, ctrl, x0, t_final=t_final,
                                                  dt=dt, lanes=w, log=log)
        results.append(res)
    log("engine-single ...")
    t0 = time.perf_counter()
    single = simulate(plants[:1], ctrl, x0[:1], t_final=t_final, dt=dt)
    wall = time.perf_counter() - t0
    results.append(MethodResult("engine-single", wall, t_final,
                                float(round(single["t_reached"][0] / dt)) / wall))
    log("yardstick (plain numba) ...")
    results.append(_yardstick(plants, ctrl, x0, t_final=t_final, dt=dt,
                              engine=batches[paths[0][0]], log=log))
    log("numpy-batch ...")
    sim, wall, _ = numpy_batch_rk4(plants, ctrl, x0, t_final=t_final, dt=dt, wall_cap=wall_cap)
    results.append(MethodResult("numpy-batch", wall, sim, runs * sim / dt / wall, runs=runs))
    for name, solver in (("solve_ivp-RK45", _solve_ivp("RK45", t_final)),
                         ("solve_ivp-LSODA", _solve_ivp("LSODA", t_final)),
                         ("python-control", _python_control(t_final, dt))):
        log(f"{name} ...")
        sim, wall = _capped_single(plants[0], ctrl, x0[0], t_final=t_final, wall_cap=wall_cap,
                                   solver=solver)
        results.append(MethodResult(name, wall, sim, sim / dt / wall,
                                    note="rtol 1e-8" + (", capped" if sim < t_final else "")))
    engine_rate = results[0].step_runs_per_s
    yard = next(r for r in results if r.name == "yardstick")
    for r in results:
        r.ratio_to_engine = r.step_runs_per_s / engine_rate
    import numba

    threads = numba.get_num_threads()
    log("FP64 peak of the cores used ...")
    peak = fp64_peak(threads)
    lane_kernel = batches[paths[0][0]].info
    ops = _step_operations(plants, ctrl, x0, dt, width) if width > 1 else None
    same = None
    if width > 1:  # outcomes of the two paths, run by run
        a, b = batches["engine-lanes"], batches["engine-scalar"]
        same = {"diverged_equal": bool(np.array_equal(a["diverged"], b["diverged"])),
                "settled_equal": bool(np.array_equal(a["settled"], b["settled"]))}
    report = {
        "machine": f"{platform.machine()} {_cpu_model()}, {_cpu_count()} cores, "
                   f"{platform.python_implementation()} {platform.python_version()}, "
                   f"numba {_numba_version()}",
        "runs": runs, "t_final": t_final, "dt": dt, "wall_cap_s": wall_cap, "seed": seed,
        "threads": threads,
        "path": ({"lanes": width, "block": block_width(width), "isa": support.isa,
                  "library": support.library,
                  "lane_by_lane": lane_kernel.get("lane_fallbacks", [])}
                 if width > 1 else {"lanes": 1, "reason": support.reason or "asked for"}),
        "lane_speedup": (results[0].step_runs_per_s / results[1].step_runs_per_s
                         if width > 1 else None),
        "lane_outcomes": same,
        # every engine path against the plain numba loop, same batch, same process
        "yardstick_ratio": {r.name: r.step_runs_per_s / yard.step_runs_per_s
                            for r in results if r.name in ("engine-lanes", "engine-scalar")},
        "compile_s": compile_s, "cache_load_s": load_s,
        "steal_percent": steal,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "fp64_peak": peak,
        "operations": ops,
        "methods": [asdict(r) for r in results],
    }
    if ops is not None and np.isfinite(peak["flops_per_s"]):
        report["fraction_of_peak"] = {
            r.name: ops["flops_per_step"] * r.step_runs_per_s / peak["flops_per_s"]
            for r in results if r.name in ("engine-lanes", "engine-scalar")}
    if envs:
        log("environments (gymnasium.make_vec, random actions) ...")
        report["envs"] = env_rates(envs, seconds=min(2.0, wall_cap), seed=seed, lanes=width,
                                   log=log)  # the engine rows' path
    if memory:
        log("memory of a 10 000-run batch ...")
        report["memory_10k_runs_mib"] = _memory_10k()
    return report


def _cpu_times() -> list[int] | None:
    """Aggregate CPU times from /proc/stat (user ... steal), or None off Linux."""
    try:
        with open("/proc/stat") as fh:
            return [int(v) for v in fh.readline().split()[1:9]]
    except (OSError, ValueError):
        return None


def _steal_percent(before, after) -> float | None:
    if before is None or after is None:
        return None
    d = [b - a for a, b in zip(before, after, strict=True)]
    total = sum(d)
    return 100.0 * d[7] / total if total > 0 else None


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def _numba_version() -> str:
    import numba

    return numba.__version__


def _cpu_count() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def format_report(report: dict) -> str:
    """The report of :func:`run_benchmark` as a text table: one line per method, then the
    compile time, peak memory and CPU steal."""
    path = report["path"]
    if path["lanes"] > 1:
        fb = path["lane_by_lane"]
        blk = path.get("block", path["lanes"])  # reports before blocks of two vectors
        path_txt = (f"lanes, {path['lanes']} runs per vector, {blk} per block ({path['isa']}, "
                    f"vector math from {path['library']}); lane by lane: "
                    f"{', '.join(fb) if fb else 'nothing'}")
    else:
        path_txt = f"scalar ({path['reason']})"
    lines = [f"machine: {report['machine']}; {report['threads']} threads",
             f"closed loop: qube-servo-2, paper-1 start, +-20% parameters, tuned-nominal design "
             f"(86 states); {report['runs']} runs x {report['t_final']:g} s at dt = "
             f"{report['dt']:g} s",
             f"engine path: {path_txt}",
             f"{'method':18s} {'wall (s)':>9s} {'simulated (s)':>14s} {'step·runs/s':>12s} "
             f"{'vs engine':>10s}  note"]
    first = report["methods"][0]["name"]
    for m in report["methods"]:
        speed = 1.0 / m["ratio_to_engine"] if m["ratio_to_engine"] else float("inf")
        faster = "" if m["name"] == first else f"(engine {speed:.3g}x faster) "
        lines.append(f"{m['name']:18s} {m['wall_s']:9.2f} {m['simulated_s']:14.4g} "
                     f"{m['step_runs_per_s']:12.3g} {m['ratio_to_engine']:10.3g}  "
                     f"{faster}{m['note']}")
    if report.get("lane_speedup"):
        o = report["lane_outcomes"]
        lines.append(f"lanes / scalar: {report['lane_speedup']:.2f}x step·runs/s; same "
                     f"diverged runs: {'yes' if o['diverged_equal'] else 'NO'}, same settled "
                     f"runs: {'yes' if o['settled_equal'] else 'NO'}")
    ys = report.get("yardstick_ratio")
    if ys:
        lines.append("against the yardstick (plain numba, the same loop): "
                     + ", ".join(f"{k} {v:.2f}x" for k, v in ys.items()))
    for name in report["compile_s"]:
        load = report["cache_load_s"].get(name)
        lines.append(f"{name}: compile {report['compile_s'][name]:.1f} s (empty cache), "
                     f"cache load {'n/a' if load is None else f'{load:.2f} s'} (fresh process)")
    pk = report["fp64_peak"]
    ops = report.get("operations")
    if ops is not None:
        calls = ops["math_calls_per_step"]
        lines.append(f"per run and step: {ops['flops_per_step']:.0f} FLOPs and "
                     f"{sum(calls.values()):.0f} math calls ("
                     + ", ".join(f"{k} {v:.0f}" for k, v in calls.items()) + ")")
    if np.isfinite(pk["flops_per_s"]):
        frac = report.get("fraction_of_peak", {})
        lines.append(f"FP64 peak of the {pk['threads']} threads: {pk['flops_per_s'] / 1e9:.1f} "
                     f"GFLOP/s measured ({pk['note']})"
                     + "".join(f"; {k} reaches {100 * v:.1f} %" for k, v in frac.items()))
    steal = report.get("steal_percent", {})
    lines.append(f"peak RSS {report['peak_rss_mib']:.0f} MiB"
                 + "".join(f"; CPU steal by the host during {k}: {v:.0f} %"
                           for k, v in steal.items() if v is not None))
    for e in report.get("envs", []):
        lines.append(f"environment {e['env']} x {e['num_envs']}: {e['env_steps_per_s']:.3g} "
                     f"env-steps/s ({_path(e.get('lanes', 1))}; random actions, "
                     f"{e['episodes_ended']} episodes ended and reset in {e['steps']} steps)")
    if "memory_10k_runs_mib" in report:
        lines.append(f"10 000 runs without trajectories: +{report['memory_10k_runs_mib']:.0f} MiB")
    return "\n".join(lines)


def main_json(report: dict, path) -> None:
    with open(path, "w") as fh:
        json.dump(report, fh, indent=2)
