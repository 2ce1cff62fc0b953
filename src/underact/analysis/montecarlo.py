"""Monte Carlo robustness with confidence intervals, stored as a resumable Parquet dataset.

Every physical parameter the plant type declares uncertain is multiplied by its own factor,
drawn jointly per run (:func:`underact.registry.draw_factors`). ``uniform``: factor uniform
in [1 - u, 1 + u]. ``normal``: factor 1 + u Z with Z standard normal (a draw with a factor
<= 0 is an error, never clipped). Run i draws from its own stream
``SeedSequence(seed).spawn(n)[i]``, so a run's plant depends on neither the batch size nor
the chunking, and several uncertainty levels share their random numbers. The controller
is always built on the nominal plant, and every controller sees the same draws (a paired
comparison).

The study runs in a loop (``loop``, :mod:`underact.loops`). In the ideal loop success means
the run settled within the horizon (every position inside its band, held for the
observer's hold, 1 s by default), and a run stops early once settled or diverged
(``early_exit``; without it a settled run goes on to the horizon and its residuals are
measured). In the rig loop every run also draws the rig's spread (from the second child of
its stream: the same unit for every controller and level), and succeeds when it is
balanced (:class:`underact.observers.rig.Balanced`); with ``early_exit`` a run whose
pendulum stays within a fifth of the balance tolerance for 2 s stops there, balanced, else
it runs to the horizon. Every row says
its ``loop``, its ``success`` and its ``outcome``.

Storage: ``DIR/runs/`` holds one Parquet file per (level, controller, chunk), each row one
run with its run id, seed, spawn key, every factor, the initial state, the controller and
every metric; ``DIR/manifest.json`` the command's configuration. A file is written under a
temporary name and renamed, so a reader never sees half a chunk. Running the same command
on the same DIR skips the chunks already there: a killed study resumes, and the final table
equals an uninterrupted run's. ``pandas.read_parquet("DIR/runs")`` reads it all.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import socket
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._version import __version__
from ..controllers.files import make_controller
from ..disturbances.sine import SineDisturbance
from ..errors import ConfigError
from ..loops import loop_from_dict, make_loop
from ..observers.rig import balance_residual_column
from ..registry import DISTRIBUTIONS, draw_factors, plant_entry, plant_for
from ..simulation.lanes import LANE_WIDTHS, lane_support, path_name
from ..simulation.simulate import simulate
from .robust_study import ScenarioOutcome

__all__ = ["DISTRIBUTIONS", "draw_factors", "draw_extras", "arrow_columns",
           "write_parquet_atomic", "MonteCarloSpec", "run_montecarlo",
           "compute_chunk", "connect", "run_on_dask", "summarize", "paired_comparison",
           "read_runs", "rerun_row"]

@dataclass(frozen=True)
class MonteCarloSpec:
    """What a Monte Carlo study runs; saved as DIR/manifest.json and checked on resume.

    ``x0_spread``: half-widths (state units), one per state or one for all, of a uniform
    offset added to the scenario's initial state per run; empty for none.
    ``disturbance_range``: (low, high) of a sine disturbance amplitude drawn uniformly per run,
    in units of the nominal plant's ``disturbance_scale`` (m g l for a pendulum), at the
    scenario's frequency; ``None`` keeps the scenario's own disturbance.
    """

    plant: str
    scenario: str
    controllers: tuple
    runs: int
    levels: tuple
    seed: int = 0
    distribution: str = "uniform"
    t_final: float | None = None
    dt: float = 1e-4
    chunk: int = 250
    x0_spread: tuple = ()
    disturbance_range: tuple | None = None
    early_exit: bool = True
    # the engine path of every chunk (runs per SIMD vector; 1 = scalar). None: this machine's
    # automatic choice when the study starts, recorded in the manifest; a resume runs the
    # recorded path, so every chunk of a study is computed alike (docs/numerics.md)
    lanes: int | None = None
    # the loop every run is in (underact.loops): "ideal", "rig", or a loop's to_dict();
    # stored as its to_dict(), so the manifest names every option of the rig
    loop: object = "ideal"

    def __post_init__(self) -> None:  # noqa: C901, PLR0912 (a flat list of independent field checks)
        entry = plant_entry(self.plant)
        sc = entry.scenario(self.scenario)
        lp = make_loop(self.loop) if isinstance(self.loop, str) else loop_from_dict(self.loop)
        if lp.name == "rig":
            lp.check_entry(entry)
            lp.period(self.dt)
        object.__setattr__(self, "loop", lp.to_dict())
        if not self.controllers:
            raise ConfigError("controller: give at least one controller")
        if not (isinstance(self.runs, int) and self.runs >= 1):
            raise ConfigError(f"runs: must be an integer >= 1, got {self.runs!r}")
        if not self.levels:
            raise ConfigError("uncertainty: give at least one level")
        for u in self.levels:
            if not (isinstance(u, (int, float)) and math.isfinite(u) and 0 <= u < 1):
                raise ConfigError(f"uncertainty: each level must lie in [0, 1), got {u!r} (a "
                                  f"factor 1 - u <= 0 would make a mass or length <= 0)")
        if self.distribution not in DISTRIBUTIONS:
            raise ConfigError(f"distribution: must be one of {', '.join(DISTRIBUTIONS)}, got "
                              f"{self.distribution!r}")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ConfigError(f"seed: must be an integer >= 0, got {self.seed!r}")
        if not (isinstance(self.chunk, int) and self.chunk >= 1):
            raise ConfigError(f"chunk: must be an integer >= 1, got {self.chunk!r}")
        n = len(sc.x0)
        if len(self.x0_spread) not in (0, 1, n):
            raise ConfigError(f"x0-spread: give one half-width or {n} (one per state), got "
                              f"{len(self.x0_spread)}")
        for v in self.x0_spread:
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"x0-spread: each half-width must be finite and >= 0, got {v!r}")
        if self.lanes is not None and (isinstance(self.lanes, bool) or
                                       self.lanes not in LANE_WIDTHS):
            raise ConfigError(f"lanes: must be 1 (scalar), 4 or 8 runs per vector, got "
                              f"{self.lanes!r}")
        if self.disturbance_range is not None:
            r = self.disturbance_range
            if not (len(r) == 2 and all(isinstance(v, (int, float)) and math.isfinite(v)
                                        for v in r) and 0 <= r[0] <= r[1]):
                raise ConfigError(f"disturbance: give LOW:HIGH with 0 <= LOW <= HIGH (units of "
                                  f"the plant's disturbance scale), got {r!r}")

    def to_dict(self) -> dict:
        """The spec as plain values (the manifest's ``spec``)."""
        return {"plant": self.plant, "scenario": self.scenario,
                "controllers": list(self.controllers), "runs": self.runs,
                "levels": list(self.levels), "seed": self.seed,
                "distribution": self.distribution, "t_final": self.t_final, "dt": self.dt,
                "chunk": self.chunk, "x0_spread": list(self.x0_spread),
                "disturbance_range": (None if self.disturbance_range is None
                                      else list(self.disturbance_range)),
                "early_exit": self.early_exit, "lanes": self.lanes, "loop": dict(self.loop)}

    @classmethod
    def from_dict(cls, d: dict) -> MonteCarloSpec:
        """The spec of :meth:`to_dict` (a manifest's ``spec``)."""
        d = dict(d)
        d["controllers"] = tuple(d["controllers"])
        d["levels"] = tuple(d["levels"])
        d["x0_spread"] = tuple(d.get("x0_spread", ()))
        r = d.get("disturbance_range")
        d["disturbance_range"] = None if r is None else tuple(r)
        d.setdefault("lanes", None)  # a manifest from before the path was recorded
        d.setdefault("loop", "ideal")  # a manifest from before loops: the ideal loop
        return cls(**d)

    @property
    def n_chunks(self) -> int:
        """Chunks per (level, controller)."""
        return math.ceil(self.runs / self.chunk)

    def chunks(self):
        """Every chunk's (level index, controller index, chunk index), in the store's order."""
        return [(li, ci, k) for li in range(len(self.levels)) for k in range(self.n_chunks)
                for ci in range(len(self.controllers))]


def _chunk_path(runs_dir: Path, li: int, ci: int, k: int) -> Path:
    return runs_dir / f"part-l{li:02d}-c{ci:02d}-{k:05d}.parquet"


def draw_extras(spec: MonteCarloSpec, run_ids, x0):
    """Each run's initial state (rows) and, with ``disturbance_range``, its disturbance
    amplitude in units of the disturbance scale (None without), from the run's own stream.

    Run i draws from the first child of its factor stream ``SeedSequence(seed).spawn(n)[i]``,
    so the factors are the same with and without these options, and every level and
    controller sees the same initial states and disturbances.
    """
    run_ids = np.asarray(run_ids, dtype=np.int64)
    x0 = np.asarray(x0, float)
    xs = np.tile(x0, (run_ids.size, 1))
    rel = None if spec.disturbance_range is None else np.empty(run_ids.size)
    if not spec.x0_spread and rel is None:
        return xs, rel
    children = np.random.SeedSequence(spec.seed).spawn(spec.runs)
    half = np.broadcast_to(np.asarray(spec.x0_spread or (0.0,), float), x0.shape)
    for j, i in enumerate(run_ids):
        rng = np.random.default_rng(children[int(i)].spawn(1)[0])
        off = rng.uniform(-1.0, 1.0, size=x0.size)
        fd = rng.uniform(0.0, 1.0)
        xs[j] = x0 + half * off
        if rel is not None:
            lo, hi = spec.disturbance_range
            rel[j] = lo + (hi - lo) * fd
    return xs, rel


def arrow_columns(df):
    """``df`` with every column of strings (or None) as pandas' string type, so that each
    Parquet file of a dataset gets the same Arrow type for it (in place; returns df)."""
    for col in df.columns:
        if df[col].dtype == object and all(isinstance(v, str) or v is None for v in df[col]):
            df[col] = df[col].astype("string")
    return df


def temporary_name(path: Path) -> Path:
    """Where :func:`write_parquet_atomic` writes before the rename: a dot name."""
    return path.with_name(f".{path.name}.tmp{os.getpid()}")


def write_parquet_atomic(df, path) -> None:
    """Write ``df`` to ``path`` under a temporary name, then rename: a reader never sees
    half a file. The temporary name starts with a dot, which pyarrow's directory reader
    skips, so the half file of a process killed while writing breaks no later read."""
    path = Path(path)
    tmp = temporary_name(path)
    df.to_parquet(tmp, index=False)
    os.replace(tmp, path)


@functools.lru_cache(maxsize=4)
def _study_parts(spec_json: str):
    """What every chunk of a study needs, built once per process: spec, nominal plant,
    controllers, uncertain fields and every level's factors."""
    spec = MonteCarloSpec.from_dict(json.loads(spec_json))
    entry = plant_entry(spec.plant)
    nominal = entry.params()
    ctrls = [make_controller(c, spec.plant, nominal) for c in spec.controllers]
    fields = tuple(plant_for(nominal).uncertain_fields)
    level_factors = [draw_factors(fields, range(spec.runs), level=u, seed=spec.seed,
                                  distribution=spec.distribution, n_total=spec.runs)
                     for u in spec.levels]
    return spec, entry, nominal, ctrls, fields, level_factors


def check_study_path(spec: MonteCarloSpec, where: str = "this machine") -> None:
    """A ConfigError, in one line naming ``--lanes``, where ``spec.lanes`` cannot run here."""
    support = lane_support()
    if support.error:
        raise ConfigError(support.error)
    if spec.lanes is None or support.runs(spec.lanes):
        return
    here = (1, *support.widths)
    raise ConfigError(
        f"--lanes: this study computes every chunk with {spec.lanes} runs per vector "
        f"({path_name(spec.lanes)}), which {where} ({socket.gethostname()}) cannot run (it "
        f"runs {', '.join(path_name(w) for w in here)}); resume it where that path runs, or "
        f"start a new study with --lanes 4 (AVX2 and AVX-512 alike) or --lanes 1 (any CPU)")


def resolve_lanes(spec: MonteCarloSpec, recorded: int | None) -> MonteCarloSpec:
    """``spec`` with its engine path fixed: the one given, else the study's recorded one,
    else this machine's automatic choice for a chunk (what ``simulate`` would pick)."""
    from ..simulation.simulate import engine_width

    if spec.lanes is not None:
        return spec
    lanes = recorded if recorded is not None else engine_width(None, min(spec.chunk, spec.runs))
    return dataclasses.replace(spec, lanes=int(lanes))


def compute_chunk(spec_json: str, li: int, ci: int, k: int):
    """The rows of one chunk (level ``li``, controller ``ci``, chunk ``k``) as a DataFrame.

    A pure function of the spec: the local loop and a Dask worker call the same code.
    """
    spec, entry, nominal, ctrls, fields, level_factors = _study_parts(spec_json)
    sc = entry.scenario(spec.scenario)
    tf = spec.t_final if spec.t_final is not None else sc.t_final
    ids = np.arange(k * spec.chunk, min(spec.runs, (k + 1) * spec.chunk))
    factors = level_factors[li][ids]
    loop = loop_from_dict(spec.loop)
    lr = loop.runs(entry, nominal, [dict(zip(fields, f.tolist(), strict=True)) for f in factors],
                   ids, seed=spec.seed, n_total=spec.runs, scenario=sc, t_final=tf, dt=spec.dt,
                   early_exit=spec.early_exit)
    x0s, rel = draw_extras(spec, ids, sc.x0)
    amps = (np.full(ids.size, sc.disturbance_amplitude(nominal)) if rel is None
            else rel * float(nominal.disturbance_scale))
    dists = [SineDisturbance(float(a), sc.omega) for a in amps]
    name, ctrl = spec.controllers[ci], ctrls[ci]
    table = simulate(lr.plants, ctrl, x0s, t_final=tf, dt=spec.dt, sensor=lr.sensors,
                     elements=lr.elements, observers=lr.observers,
                     stop_on_settle=spec.early_exit, disturbance=dists, seeds=spec.seed,
                     lanes=spec.lanes)
    df = table.to_pandas()
    df["run_id"] = ids
    df["spawn_key"] = ids
    df["level"] = float(spec.levels[li])
    df["distribution"] = spec.distribution
    df["controller"] = name
    df["scenario"] = spec.scenario
    df["loop"] = loop.name
    df["success"] = df[loop.success].astype(bool)  # the loop's own criterion
    df["outcome"] = outcomes(df, loop.success)
    for key in (lr.draws[0] if lr.draws else {}):  # the rig's draw of each run
        df[key] = [d[key] for d in lr.draws]
    df["version"] = __version__
    df["engine_lanes"] = int(table.info["lanes"])  # the path that computed the chunk
    df["engine_isa"] = path_name(int(table.info["lanes"]))
    df["engine_host"] = socket.gethostname()
    for j, f in enumerate(fields):
        df[f"factor_{f}"] = factors[:, j]
    df["x0"] = [list(map(float, x)) for x in x0s]
    df["disturbance_amplitude"] = amps
    # the whole configuration of each run: `underact rerun` replays it exactly
    df["run_config"] = [json.dumps(c) for c in table.configs]
    return arrow_columns(df)  # one Arrow type per column in every chunk


def outcomes(df, success: str) -> list[str]:
    """Each row's outcome in words: the loop's success (``settled``, ``balanced``),
    ``diverged``, ``track limit`` (the rig's end of travel), or ``not <success>`` (a limit
    cycle, a slow tail, a pendulum off upright at the end)."""
    hit = df["track_limit_hit"].to_numpy(bool) if "track_limit_hit" in df else \
        np.zeros(len(df), bool)
    return [success if ok else "diverged" if dv else "track limit" if th else f"not {success}"
            for ok, dv, th in zip(df[success].to_numpy(bool), df["diverged"].to_numpy(bool),
                                  hit, strict=True)]


ENGINE_COLUMNS = ("engine_lanes", "engine_isa", "engine_host")


def _chunk_record(df) -> dict:
    """What the manifest keeps of a chunk: the path that computed it and where."""
    if not set(ENGINE_COLUMNS) <= set(df.columns):  # a chunk from before paths were recorded
        return {"lanes": None, "isa": "unrecorded", "host": None}
    return {"lanes": int(df["engine_lanes"].iloc[0]), "isa": str(df["engine_isa"].iloc[0]),
            "host": str(df["engine_host"].iloc[0])}


def _engine_columns_of(path):
    """The engine columns of one chunk file (those it has)."""
    import pyarrow.parquet as pq

    have = set(pq.read_schema(path).names)
    return pq.read_table(path, columns=[c for c in ENGINE_COLUMNS if c in have]).to_pandas()


def _write_json_atomic(obj, path: Path) -> None:
    tmp = temporary_name(path)
    tmp.write_text(json.dumps(obj, indent=2))
    os.replace(tmp, path)


def _open_manifest(spec: MonteCarloSpec, out: Path, mpath: Path):
    """(the spec with its engine path resolved, its JSON, the manifest to write): the
    study's recorded path on a resume, every controller and draw built (so a bad one fails
    before any write), and a folder holding another study refused."""
    old = json.loads(mpath.read_text()) if mpath.exists() else None
    old_spec = None
    if old is not None and isinstance(old.get("spec"), dict):
        old_spec = MonteCarloSpec.from_dict(old["spec"]).to_dict()
    # the engine path: the study's recorded one on a resume, so every chunk is computed alike
    spec = resolve_lanes(spec, old_spec.get("lanes") if old_spec else None)
    if old_spec is not None and old_spec["lanes"] is None:  # recorded before paths were
        old_spec["lanes"] = spec.lanes
    spec_json = json.dumps(spec.to_dict(), sort_keys=True)
    fields = _study_parts(spec_json)[4]  # builds every controller and draw: fails before any write
    check_study_path(spec)
    manifest = {"version": __version__, "spec": spec.to_dict(), "fields": list(fields),
                "success": loop_from_dict(spec.loop).describe(),
                "layout": "runs/part-l*-c*-*.parquet",
                "chunks": {}}
    if old is not None:
        if old_spec is not None and old_spec["lanes"] != spec.lanes and \
                {**old_spec, "lanes": spec.lanes} == manifest["spec"]:
            raise ConfigError(f"--lanes: the study in {out} computes every chunk with "
                              f"{old_spec['lanes']} runs per vector ({path_name(old_spec['lanes'])}"
                              f"); resume it without --lanes, or use a new folder")
        if old_spec != manifest["spec"]:
            raise ConfigError(f"--out: {out} holds another study ({mpath}); use a new folder")
        manifest["chunks"] = dict(old.get("chunks", {}))
    return spec, spec_json, manifest


def run_montecarlo(spec: MonteCarloSpec, out, *, progress=None, scheduler=None) -> list[Path]:
    """Run (or resume) the study into ``out``; return the chunk files, in order.

    Every controller is built, the scheduler reached and the manifest compared with an
    existing one before any file is written; a DIR holding another study is an error.
    ``progress``: a :class:`underact.progress.RunProgress` (or None). ``scheduler``: the
    address of a Dask distributed scheduler (or a ``dask.distributed.Client``); its workers
    compute the chunks and this process writes them.
    """
    out = Path(out)
    mpath = out / "manifest.json"
    spec, spec_json, manifest = _open_manifest(spec, out, mpath)
    client = connect(scheduler) if scheduler is not None else None
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    for p in sorted(runs_dir.glob("part-*.parquet")):  # chunks of a killed run: from their rows
        if p.name not in manifest["chunks"]:
            manifest["chunks"][p.name] = _chunk_record(_engine_columns_of(p))
    _write_json_atomic(manifest, mpath)

    def store(df, path):
        """The chunk's file (atomically), and its path for the manifest: written once the
        study ends, or recovered from the chunk's own rows by the resume of a killed one."""
        write_parquet_atomic(df, path)
        manifest["chunks"][path.name] = _chunk_record(df)

    chunks = spec.chunks()
    paths = [_chunk_path(runs_dir, li, ci, k) for li, ci, k in chunks]
    size = {c: min(spec.runs, (c[2] + 1) * spec.chunk) - c[2] * spec.chunk for c in chunks}
    todo = [(c, p) for c, p in zip(chunks, paths, strict=True) if not p.exists()]
    if progress:
        progress.start(sum(size.values()), skipped=sum(size[c] for c in chunks) -
                       sum(size[c] for c, _ in todo))

    def label(c):
        return f"level {spec.levels[c[0]]:g}, {spec.controllers[c[1]]}"

    if client is None:
        for c, path in todo:
            store(compute_chunk(spec_json, *c), path)
            if progress:
                progress.advance(size[c], label(c))
    else:
        run_on_dask(client, spec_json, todo, progress=progress,
                    sizes=size, label=label, store=store)
    _write_json_atomic(manifest, mpath)
    if progress:
        progress.finish()
    return paths


# --- Dask ---------------------------------------------------------------------------------------
def connect(scheduler):
    """A ``dask.distributed.Client`` for ``scheduler`` (an address, or a Client as is); an
    unreachable scheduler is a ConfigError naming ``--scheduler``."""
    try:
        from dask.distributed import Client
    except ImportError as exc:  # the "dask" extra is missing
        raise ConfigError("--scheduler: needs Dask's distributed scheduler (pip install "
                          "'underact[dask]')") from exc
    if isinstance(scheduler, Client):
        return scheduler
    try:
        return Client(str(scheduler), timeout="5s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(f"--scheduler: cannot reach a Dask scheduler at {scheduler!r} "
                          f"({type(exc).__name__}: {exc})") from None


_CHUNK_LOCK = threading.Lock()


def _use_worker_share(workers_per_host: dict) -> None:
    """Set numba's thread count on this Dask worker to its share of the host's cores: the
    cores divided among the study's workers on that host (at least 1)."""
    import numba
    from dask.distributed import get_worker
    from distributed.comm import get_address_host

    host = get_address_host(get_worker().address)
    share = max(1, (os.cpu_count() or 1) // int(workers_per_host.get(host, 1)))
    numba.set_num_threads(min(numba.config.NUMBA_NUM_THREADS, share))


def _dask_chunk(spec_json, c, workers_per_host):
    """A chunk on a Dask worker: one chunk at a time per worker process (numba's default
    threading layer is not safe under concurrent parallel calls), on its share of cores."""
    with _CHUNK_LOCK:
        _use_worker_share(workers_per_host)
        return c, compute_chunk(spec_json, *c)


def _dask_warm(spec_json, workers_per_host):
    """Build the study's controllers and compile (or load) each controller's kernel once on
    this worker: one 1-run chunk of two steps. Returns the seconds it took."""
    import time as _time

    t0 = _time.perf_counter()
    spec, entry, nominal, ctrls, fields, _ = _study_parts(spec_json)
    check_study_path(spec, "this worker")
    sc = entry.scenario(spec.scenario)
    with _CHUNK_LOCK:
        _use_worker_share(workers_per_host)
        lr = loop_from_dict(spec.loop).runs(entry, nominal, [{}], [0], seed=spec.seed,
                                            n_total=spec.runs, scenario=sc,
                                            t_final=2 * spec.dt, dt=spec.dt)
        for ctrl in ctrls:  # the study's own kernel: its loop's sensor, elements, observers
            simulate(lr.plants, ctrl, np.asarray(sc.x0, float)[None, :], t_final=2 * spec.dt,
                     dt=spec.dt, stop_on_settle=True, lanes=spec.lanes, sensor=lr.sensors,
                     elements=lr.elements, observers=lr.observers,
                     disturbance=[SineDisturbance(0.0, sc.omega)], seeds=spec.seed)
    return _time.perf_counter() - t0


def run_on_dask(client, spec_json: str, todo, *, progress=None, sizes=None, label=None,
                store=write_parquet_atomic):
    """Compute the chunks ``todo`` ((chunk, path) pairs) on the client's workers and write
    each as it arrives (``store(df, path)``). Every worker is warmed up first (its compile
    paid once)."""
    from dask.distributed import as_completed
    from distributed.comm import get_address_host

    workers = client.scheduler_info()["workers"]
    if not workers:
        raise ConfigError("--scheduler: the Dask cluster has no workers")
    per_host: dict = {}
    for addr in workers:
        h = get_address_host(addr)
        per_host[h] = per_host.get(h, 0) + 1
    # one warm-up task pinned to each worker: the compile (or cache load) is paid there once
    warm = client.gather([client.submit(_dask_warm, spec_json, per_host, workers=[w],
                                        allow_other_workers=False, pure=False)
                          for w in workers])
    if progress:
        progress.note(f"dask: {len(workers)} workers on {len(per_host)} host(s), warmed up in "
                      f"{max(warm):.1f} s (compile or cache load, once per worker)")
    if not todo:
        return
    where = dict(todo)
    futures = [client.submit(_dask_chunk, spec_json, c, per_host, pure=False) for c, _ in todo]
    for fut in as_completed(futures):
        c, df = fut.result()
        store(df, where[c])
        fut.release()
        if progress:
            progress.advance(sizes[c] if sizes else len(df), label(c) if label else "")


def read_runs(out):
    """All rows of a study in run order: level, controller, run id."""
    import pandas as pd

    df = pd.read_parquet(Path(out) / "runs")
    return df.sort_values(["level", "controller", "run_id"], kind="stable").reset_index(
        drop=True)


def summarize(df, order=None) -> list[dict]:
    """Per (level, controller): success with its Wilson 95 % interval, diverged and neither
    counts, settling-time and peak-|u| quantiles (of the runs that settled / did not
    diverge). ``order``: the controllers' order (default: as they appear)."""
    out = []
    groups = dict(iter(df.groupby(["level", "controller"], sort=False)))
    names = list(order) if order is not None else list(dict.fromkeys(df["controller"]))
    keys = sorted(groups, key=lambda k: (k[0], names.index(k[1])))
    for level, name in keys:
        g = groups[(level, name)]
        crit = "success" if "success" in g else "settled"  # a study from before loops
        o = ScenarioOutcome(scenario=str(g["scenario"].iloc[0]) if "scenario" in g else "",
                            success=g[crit].to_numpy(bool),
                            diverged=g["diverged"].to_numpy(bool),
                            settling_time_s=g["settling_time_s"].to_numpy(float),
                            peak_abs_u=g["peak_abs_u"].to_numpy(float))
        lo, hi = o.wilson

        def measured(v: float):
            return None if math.isnan(v) else v

        loop = str(g["loop"].iloc[0]) if "loop" in g else "ideal"
        extra = {}
        q_u = balance_residual_column(g.columns)
        if q_u is not None:  # the rig: the pendulum at the end
            res = g.loc[g["success"], q_u].to_numpy(float)
            extra["residual_q_u"] = {"median": float(np.median(res)) if res.size else None,
                                     "p95": float(np.quantile(res, 0.95)) if res.size
                                     else None}
            extra["saturated_fraction_median"] = float(g["saturated_fraction"].median())
            extra["track_limit"] = int(g["track_limit_hit"].sum()) \
                if "track_limit_hit" in g else 0
        out.append({"level": float(level), "controller": name, "runs": o.n, "loop": loop,
                    "success": "balanced" if loop == "rig" else "settled",
                    "succeeded": o.n_success, "settled": int(g["settled"].sum()),
                    "diverged": o.n_diverged, "neither": o.n_neither, **extra,
                    "success_rate": o.success_rate, "wilson_low": lo, "wilson_high": hi,
                    "settling_time_s": {"p10": measured(o.settling_time_quantile(0.1)),
                                        "median": measured(o.settling_time_quantile(0.5)),
                                        "p90": measured(o.settling_time_quantile(0.9))},
                    "peak_abs_u": {"median": measured(o.peak_abs_u_quantile(0.5)),
                                   "p95": measured(o.peak_abs_u_quantile(0.95)),
                                   "max": measured(o.peak_abs_u_quantile(1.0))}})
    return out


def paired_comparison(df, a: str, b: str, level: float) -> dict:
    """McNemar's exact test of success, controller ``a`` against ``b``, on the same draws.

    Success is the study's loop's (``settled`` or ``balanced``). Only the discordant pairs
    count: ``a_only`` runs where a succeeded and b did not, ``b_only``
    the reverse; under equal success rates each discordant pair is a fair coin
    (scipy's exact binomial test, two-sided).
    """
    from scipy.stats import binomtest

    crit = "success" if "success" in df else "settled"  # the loop's own criterion
    ga = df[(df["level"] == level) & (df["controller"] == a)].set_index("run_id")[crit]
    gb = df[(df["level"] == level) & (df["controller"] == b)].set_index("run_id")[crit]
    ga, gb = ga.align(gb, join="inner")
    a_only = int((ga & ~gb).sum())
    b_only = int((~ga & gb).sum())
    n = a_only + b_only
    p = float(binomtest(a_only, n, 0.5).pvalue) if n else 1.0
    return {"level": float(level), "a": a, "b": b, "pairs": int(ga.size), "a_only": a_only,
            "b_only": b_only, "p_value": p, "significant": bool(p < 0.05)}


def plot_study(df, summary: list[dict], path, *, input_unit: str = "") -> None:
    """Histograms of settling time and peak |u| per controller (first level), and success
    against uncertainty with Wilson 95 % bars when there are several levels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    levels = sorted({s["level"] for s in summary})
    names = list(dict.fromkeys(s["controller"] for s in summary))
    ncol = 3 if len(levels) > 1 else 2
    fig, axes = plt.subplots(1, ncol, figsize=(5 * ncol, 3.8))
    first = df[df["level"] == levels[0]]

    def common_bins(values, log: bool):
        v = np.concatenate([x for x in values if x.size]) if any(x.size for x in values) \
            else np.array([1.0])
        lo, hi = float(v.min()), float(v.max())
        if hi <= lo:  # every run the same: a visible bin around it
            lo, hi = lo * 0.95 if lo > 0 else lo - 0.05, hi * 1.05 if hi > 0 else hi + 0.05
        return np.logspace(np.log10(lo), np.log10(hi), 31) if log else np.linspace(lo, hi, 31)

    groups = [first[first["controller"] == name] for name in names]
    rig = "loop" in first and (first["loop"] == "rig").any()
    crit = "success" if "success" in first else "settled"
    q_u = balance_residual_column(first.columns) if rig else None
    # the first panel: settling times (ideal loop), the pendulum's residual on a rig
    col, xlabel, log0 = ((q_u, f"max |{q_u[len('balance_residual_'):]}| over the last second "
                          f"(rad)", True) if rig
                         else ("settling_time_s", "settling time (s)", False))
    ts_all = [g.loc[g[crit], col].to_numpy(float) for g in groups]
    pk_all = [g.loc[~g["diverged"], "peak_abs_u"].to_numpy(float) for g in groups]
    pk_all = [v[v > 0] for v in pk_all]
    if log0:
        ts_all = [v[v > 0] for v in ts_all]
    tb, pb = common_bins(ts_all, log0), common_bins(pk_all, True)
    word = "balanced" if rig else "settled"
    for i, (name, g, ts, pk) in enumerate(zip(names, groups, ts_all, pk_all, strict=True)):
        if ts.size:
            axes[0].hist(ts, bins=tb, alpha=0.5, color=f"C{i}",
                         label=f"{name} ({ts.size}/{len(g)} {word})")
        if pk.size:
            axes[1].hist(pk, bins=pb, alpha=0.5, color=f"C{i}", label=name)
    if log0:
        from matplotlib.ticker import NullFormatter

        axes[0].set_xscale("log")
        axes[0].xaxis.set_minor_formatter(NullFormatter())  # no crowded minor labels
    axes[0].set_xlabel(xlabel)
    axes[0].set_ylabel("runs")
    where = "rig loop" if rig else "ideal loop"
    axes[0].set_title(f"{word} runs, uncertainty ±{100 * levels[0]:g} % ({where})", fontsize=9)
    axes[1].set_xscale("log")
    axes[1].set_xlabel(f"peak |u| ({input_unit})" if input_unit else "peak |u|")
    axes[1].set_title("runs that did not diverge", fontsize=9)
    for ax in axes[:2]:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    if len(levels) > 1:
        ax = axes[2]
        for i, name in enumerate(names):
            rows = sorted((s for s in summary if s["controller"] == name),
                          key=lambda s: s["level"])
            x = np.array([100 * s["level"] for s in rows])
            y = np.array([s["success_rate"] for s in rows])
            lo = y - np.array([s["wilson_low"] for s in rows])
            hi = np.array([s["wilson_high"] for s in rows]) - y
            ax.errorbar(x, 100 * y, yerr=100 * np.vstack([lo, hi]), marker="o", capsize=3,
                        color=f"C{i}", label=name)
        ax.set_xlabel("uncertainty (± %)")
        ax.set_ylabel(f"{word} (%), Wilson 95 %")
        ax.set_ylim(-2, 102)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


METRIC_COLUMNS = ("settled", "settling_time_s", "diverged", "divergence_time_s",
                  "peak_abs_u", "control_energy", "saturated_fraction", "t_reached")


def rerun_row(out, run_id: int, *, controller: str | None = None,
              level: float | None = None) -> tuple[dict, dict, dict]:
    """Run one stored row again from its own ``run_config``: (stored metrics, re-run metrics,
    paths), ``paths`` holding the row's engine path (``stored``), the re-run's (``rerun``,
    the row's own where this machine runs it) and ``dt``.

    ``controller`` and ``level`` select the row when the study has several; a choice that
    matches no row, or several, is a ConfigError listing what there is.
    """
    from ..scenarios import simulate_from_config

    df = read_runs(out)
    sel = df[df["run_id"] == int(run_id)]
    for col, val, opt in (("controller", controller, "--controller"),
                          ("level", level, "--level")):
        if val is not None:
            sel = sel[sel[col] == val]
        elif sel[col].nunique() > 1:
            raise ConfigError(f"{opt}: the study has several ({', '.join(map(str, sorted(set(sel[col]))))}); "
                              f"choose one")
    if len(sel) != 1:
        raise ConfigError(f"run id {run_id}: {len(sel)} rows match in {out} (run ids 0.."
                          f"{int(df['run_id'].max())}, controllers "
                          f"{', '.join(sorted(set(df['controller'])))}, levels "
                          f"{', '.join(map(str, sorted(set(df['level']))))})")
    row = sel.iloc[0]
    res = simulate_from_config(json.loads(row["run_config"]))
    stored = {k: (None if isinstance(row[k], float) and math.isnan(row[k]) else row[k].item()
                  if hasattr(row[k], "item") else row[k]) for k in METRIC_COLUMNS}
    again = {k: res.metrics.get(k) for k in METRIC_COLUMNS}
    cfg = json.loads(row["run_config"])
    return stored, again, {"stored": cfg.get("lanes"), "rerun": res.config.get("lanes"),
                           "dt": float(cfg["dt"])}
