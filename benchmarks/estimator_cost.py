"""What adapting a costs per step: the default `tuned` (with the estimator of a, 17 more
states) against `tuned-nominal` (the same gains, a fixed), side by side in one process.

The same batch (qube-servo-2, the paper-1 start, plants within +-20 %, no early exit) runs
alternately A B A B; the best wall time of each is compared and the ratio printed.

    python benchmarks/estimator_cost.py [--runs 200] [--t-final 2] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import underact as ua


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--t-final", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    entry = ua.plant_entry("qube-servo-2")
    nom = entry.params()
    plants = ua.random_plants(nom, args.runs, spread=0.2, seed=0)
    x0 = np.tile(entry.scenario("paper-1").x0, (args.runs, 1))
    ctrls = {name: ua.FiniteTimeController(ua.preset_design(name, entry), nom, warn=False)
             for name in ("tuned-nominal", "tuned")}
    for c in ctrls.values():  # compile or load each kernel first
        ua.simulate(plants[:1], c, x0[:1], t_final=1e-3)
    best = dict.fromkeys(ctrls, np.inf)
    steps = {}
    for _ in range(args.repeats):
        for name, c in ctrls.items():
            t0 = time.perf_counter()
            t = ua.simulate(plants, c, x0, t_final=args.t_final)
            best[name] = min(best[name], time.perf_counter() - t0)
            steps[name] = float(np.sum(np.round(np.asarray(t["t_reached"]) / 1e-4)))
    for name in ctrls:
        print(f"{name:14s} {ctrls[name].n_states + 4:4d} states  best {best[name]:.3f} s  "
              f"{steps[name] / best[name]:.3e} step·runs/s")
    rate = {n: steps[n] / best[n] for n in ctrls}
    print(f"tuned / tuned-nominal speed: {rate['tuned'] / rate['tuned-nominal']:.3f} "
          f"(runs that diverge stop early, so the step counts differ)")


if __name__ == "__main__":
    main()
