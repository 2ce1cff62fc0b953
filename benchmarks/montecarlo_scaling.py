"""What early exit saves, and what a two-worker Dask LocalCluster gives, on one Monte Carlo
study: 1000 runs of `paper-1` at +-20 % on qube-servo-2, tuned against LQR (the README's).

Three runs of the same study, side by side in one process, each into its own folder:

- local, early exit (the default: a run stops once settled or diverged);
- local, no early exit (every settled run goes on to the horizon);
- Dask LocalCluster, two worker processes with one thread each, early exit (wall time with
  and without the cluster's start and its workers' warm-up).

It prints the wall times, their ratios, and whether the Dask table equals the local one
row for row (it does bit for bit when both load the kernel from the cache; the process that
compiled it differs in the last bits, docs/numerics.md).

    python benchmarks/montecarlo_scaling.py [--runs 1000] [--out /tmp/mc-scaling]
"""

from __future__ import annotations

import argparse
import os
import shutil
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--scenario", default="paper-1")
    ap.add_argument("--out", default="/tmp/mc-scaling")
    args = ap.parse_args()
    from dask.distributed import LocalCluster

    from underact.analysis.montecarlo import MonteCarloSpec, read_runs, run_montecarlo

    out = Path(args.out)
    shutil.rmtree(out, ignore_errors=True)
    base = dict(plant="qube-servo-2", scenario=args.scenario, controllers=("tuned", "lqr"),
                runs=args.runs, levels=(0.2,), seed=1, chunk=125)
    # compile or load both kernels first (not timed)
    run_montecarlo(MonteCarloSpec(**{**base, "runs": 1, "t_final": 1e-3}), out / "warm")
    t = {}
    t0 = time.perf_counter()
    run_montecarlo(MonteCarloSpec(**base), out / "local")
    t["local, early exit"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    run_montecarlo(MonteCarloSpec(**base, early_exit=False), out / "local-full")
    t["local, no early exit"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        t_up = time.perf_counter() - t0
        from dask.distributed import Client

        with Client(cluster) as client:
            t1 = time.perf_counter()
            run_montecarlo(MonteCarloSpec(**base), out / "dask", scheduler=client)
            t["dask, 2 workers (study)"] = time.perf_counter() - t1
    t["dask, 2 workers (with cluster start)"] = t["dask, 2 workers (study)"] + t_up
    a, b = read_runs(out / "local"), read_runs(out / "dask")
    full = read_runs(out / "local-full")
    cpu = os.cpu_count()
    print(f"{args.runs} runs x 2 controllers of {args.scenario} at +-20 % on qube-servo-2, "
          f"{cpu} cores")
    for k, v in t.items():
        print(f"  {k:40s} {v:7.1f} s   ({2 * args.runs / v:6.1f} runs/s)")
    print(f"  early exit saves {100 * (1 - t['local, early exit'] / t['local, no early exit']):.0f} % "
          f"(no early exit / early exit = {t['local, no early exit'] / t['local, early exit']:.2f})")
    print(f"  dask study / local = {t['dask, 2 workers (study)'] / t['local, early exit']:.2f}")
    same = a.equals(b)
    cols = ["settled", "settling_time_s", "peak_abs_u", "control_energy"]
    diff = max(float(np.nanmax(np.abs(a[c].astype(float) - b[c].astype(float)) /
                               np.maximum(np.abs(a[c].astype(float)), 1e-300)))
               for c in cols)
    print(f"  dask table equals local row for row: {same} (max relative metric difference "
          f"{diff:.1e})")
    agree = bool((a["settled"].to_numpy() == full["settled"].to_numpy()).all())
    print(f"  outcomes with and without early exit agree: {agree}")
    for name in ("tuned", "lqr"):
        g = a[a["controller"] == name]
        print(f"  {name}: {int(g['settled'].sum())}/{len(g)} settled, "
              f"{int(g['diverged'].sum())} diverged")


if __name__ == "__main__":
    main()
