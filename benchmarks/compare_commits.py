"""The engine's speed at two commits, side by side, in one run on one machine.

Checks both commits out into temporary worktrees and times the benchmark loop of
``underact bench`` (qube-servo-2, the paper-1 start, +-20 % plants, the tuned design with
81 RBF nodes, dt = 1e-4, no early exit) with each, alternating A B A B so that drift of the
host's speed hits both. Each timing runs in a fresh process after a warm-up call (compiled
or loaded from the cache); the cache is per worktree. Prints step·runs/s and the ratio.

    python benchmarks/compare_commits.py BASE_REF [NEW_REF] [--runs 200] [--t-final 10]
                                         [--repeats 2] [--threads N]

The default BASE_REF is the commit before the compiled core was built from parts
(8c3952b); NEW_REF defaults to the working tree.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# the same workload through each version's own API
_OLD = """
import time, numpy as np, underact as ua
from underact.simulation import random_plants, simulate_batch
nom = ua.plant_params("qube-servo-2")
ctrl = ua.FiniteTimeController(ua.preset_design("tuned"), nom, warn=False)
plants = random_plants(nom, {runs}, spread=0.2, seed=0)
x0 = np.tile([-np.pi / 4, 0.0, np.pi / 3, 0.0], ({runs}, 1))
simulate_batch(plants[:1], ctrl, x0[:1], t_final=1e-4)
t0 = time.perf_counter()
b = simulate_batch(plants, ctrl, x0, t_final={t_final}, dt=1e-4)
wall = time.perf_counter() - t0
print(json.dumps({{"wall": wall, "steps": float(np.sum(np.round(b.t_reached / 1e-4)))}}))
"""
_NEW = """
import time, numpy as np, underact as ua
nom = ua.plant_params("qube-servo-2")
design = ua.preset_design("tuned", ua.plant_entry("qube-servo-2"))
if hasattr(design, "a_estimator"):  # the fixed loop: a not adapted (86 states)
    design = design.with_(a_estimator=0.0)
ctrl = ua.FiniteTimeController(design, nom, warn=False)
plants = ua.random_plants(nom, {runs}, spread=0.2, seed=0)
x0 = np.tile([-np.pi / 4, 0.0, np.pi / 3, 0.0], ({runs}, 1))
ua.simulate(plants[:8], ctrl, x0[:8], t_final=1e-4)  # compile: the path a batch takes
t0 = time.perf_counter()
b = ua.simulate(plants, ctrl, x0, t_final={t_final}, dt=1e-4)
wall = time.perf_counter() - t0
print(json.dumps({{"wall": wall, "steps": float(np.sum(np.round(b["t_reached"] / 1e-4)))}}))
"""


def _worktree(ref: str, where: Path) -> Path:
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(where), ref],
                   check=True, capture_output=True)
    return where


def _code_for(src: Path) -> str:
    """The workload in that version's own API: ``ua.simulate`` once the core was built from
    parts (underact/simulation/simulate.py), ``simulate_batch`` before."""
    return _NEW if (src / "underact" / "simulation" / "simulate.py").exists() else _OLD


def _time(src: Path, code: str, cache: Path, threads: int | None) -> dict:
    env = dict(os.environ, PYTHONPATH=str(src), UNDERACT_CACHE_DIR=str(cache),
               NUMBA_CACHE_DIR=str(cache / "numba"))
    if threads:
        env["NUMBA_NUM_THREADS"] = str(threads)
    p = subprocess.run([sys.executable, "-c", "import json\n" + code], env=env,
                       capture_output=True, text=True)
    if p.returncode:
        raise SystemExit(f"the workload failed at {src}:\n{p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base", nargs="?", default="8c3952b")
    ap.add_argument("new", nargs="?", default=None, help="a ref (default: the working tree)")
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--t-final", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--threads", type=int, default=None,
                    help="NUMBA_NUM_THREADS for both sides (default: all cores)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        base = _worktree(args.base, tmp / "base")
        new = ROOT if args.new is None else _worktree(args.new, tmp / "new")
        try:
            sides = {"base": (base / "src", _code_for(base / "src")),
                     "new": (new / "src", _code_for(new / "src"))}
            rates = {"base": [], "new": []}
            for rep in range(args.repeats):
                for name, (src, code) in sides.items():
                    r = _time(src, code.format(runs=args.runs, t_final=args.t_final),
                              tmp / f"cache-{name}", args.threads)
                    rates[name].append(r["steps"] / r["wall"])
                    print(f"[{rep + 1}] {name:4s} {r['wall']:8.2f} s  "
                          f"{r['steps'] / r['wall']:.3e} step·runs/s", flush=True)
        finally:
            for w in (base, new):
                if w != ROOT:
                    subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                                    str(w)], capture_output=True)
    b, n = max(rates["base"]), max(rates["new"])
    print(f"best of {args.repeats}: base {args.base} {b:.3e}, new {args.new or 'working tree'} "
          f"{n:.3e} step·runs/s; new/base = {n / b:.2f}")


if __name__ == "__main__":
    main()
