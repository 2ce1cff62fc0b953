"""How far two engine paths are apart: a lane width against the scalar path, over whole runs
through RK4's unstable windows (docs/numerics.md, "Across machines and engine paths").

    python benchmarks/cross_path.py [--lanes 4|8] [--runs 24] [--t-final 5]

Ideal loop, no input bound, QUBE plants drawn +-20 % (seed 3); prints per design and start
whether the outcomes agree, the largest settling-time difference and the largest relative
difference of each metric, and checks them against ``CROSS_PATH``.
"""

import argparse

import numpy as np

import underact as ua
from underact.registry import random_plants
from underact.simulation.lanes import lane_support
from underact.simulation.paths import CROSS_PATH, compare_across_paths

CASES = (("tuned-nominal", "paper-1"), ("tuned", "paper-1"), ("tuned", "near-upright"))
METRICS = ("peak_abs_u", "control_energy", "ise_theta", "final_theta_hat_norm",
           "residual_theta")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    support = lane_support()
    ap.add_argument("--lanes", type=int, default=support.width, choices=(4, 8))
    ap.add_argument("--runs", type=int, default=24)
    ap.add_argument("--t-final", type=float, default=5.0)
    args = ap.parse_args()
    if args.lanes not in support.widths:
        raise SystemExit(f"--lanes {args.lanes}: not available here ({support.reason or support.widths})")
    print(f"{support.isa} CPU, lane widths {support.widths}; {args.lanes} lanes against the "
          f"scalar path, {args.runs} plants, {args.t_final:g} s, dt = 1e-4")
    entry = ua.plant_entry("qube-servo-2")
    nominal = entry.params()
    plants = random_plants(nominal, args.runs, spread=0.2, seed=3)
    print("| design, start | outcomes | settling time | " + " | ".join(METRICS) +
          " | within CROSS_PATH |")
    for preset, start in CASES:
        ctrl = ua.FiniteTimeController(ua.preset_design(preset, entry), nominal)
        x0 = np.asarray(entry.scenario(start).x0, float)
        kw = dict(t_final=args.t_final, dt=1e-4)
        ta = ua.simulate(plants, ctrl, x0, lanes=args.lanes, **kw)
        tb = ua.simulate(plants, ctrl, x0, lanes=1, **kw)
        a, b = ta.to_pandas(), tb.to_pandas()
        same = list(a.settled) == list(b.settled) and list(a.diverged) == list(b.diverged)
        dts = np.nanmax(np.abs(a.settling_time_s - b.settling_time_s).to_numpy(), initial=0.0)
        rel = []
        for c in METRICS:
            x, y = a[c].to_numpy(float), b[c].to_numpy(float)
            ok = ~np.isnan(x) & ~np.isnan(y)
            rel.append(np.max(np.abs(x[ok] - y[ok]) / np.maximum(np.abs(y[ok]), 1e-300),
                              initial=0.0))
        within = all(ok for i in range(args.runs)
                     for ok, _ in compare_across_paths(ta.row(i), tb.row(i), 1e-4).values())
        print(f"| `{preset}`, `{start}` | {'the same' if same else 'DIFFER'} "
              f"({int(b.settled.sum())} settled, {int(b.diverged.sum())} diverged) | "
              f"{1e3 * dts:.2g} ms | " + " | ".join(f"{r:.2g}" for r in rel) +
              f" | {'yes' if within else 'NO'} |")
    print(f"CROSS_PATH: {CROSS_PATH}")


if __name__ == "__main__":
    main()
