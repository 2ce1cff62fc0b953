"""The yardstick (underact.yardstick, plain numba) against the engine, on the bench's loop.

    python benchmarks/yardstick.py [--runs 64] [--times 0.05 0.1 0.5 2]

The bench's closed loop (qube-servo-2, paper-1, +-20 % plants, seed 0, tuned-nominal,
dt = 1e-4 s). For each horizon: whether the yardstick stops the same runs at the same step
as the engine, and the largest difference of the final plant states and weights between
the yardstick and the engine's scalar path, next to the difference between the engine's own
two paths (scalar and lanes) on the same runs. Early on both are round-off; the law's
fractional powers then amplify it in any two implementations alike, so the yardstick is
"the same computation" when its gap tracks the engine's own cross-path gap. Timing is
``underact bench``'s (same process, same batch).
"""

import argparse

import numpy as np

from underact.bench import _setup
from underact.simulation.lanes import lane_support
from underact.simulation.simulate import simulate
from underact.yardstick import yardstick_batch


def _final(batch, B):
    return np.stack([np.concatenate([batch.run(i).x[-1], batch.run(i).w[-1]]) for i in range(B)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=64)
    ap.add_argument("--times", type=float, nargs="+", default=[0.05, 0.1, 0.5, 2.0])
    args = ap.parse_args()
    width = lane_support().width
    dt = 1e-4
    _, ctrl, plants, x0 = _setup(args.runs, 0)
    print(f"{args.runs} runs; engine lanes: {width if width > 1 else 'none here'}")
    print(f"{'t (s)':>6s} {'same stops':>10s} {'yardstick-scalar plant':>23s} "
          f"{'weights (rel)':>13s} {'lanes-scalar plant':>19s} {'weights (rel)':>13s}")
    for T in args.times:
        n = int(round(T / dt))
        X, steps = yardstick_batch(plants, ctrl, x0, t_final=T, dt=dt)
        s = simulate(plants, ctrl, x0, t_final=T, dt=dt, save_every=n, lanes=1)
        S = _final(s, args.runs)
        ok = ~np.asarray(s["diverged"], bool)
        same = np.array_equal(np.round(s["t_reached"] / dt).astype(int), steps)
        wmax = np.max(np.abs(S[ok, 4:]))
        gap_y = (np.max(np.abs(X[ok, :4] - S[ok, :4])), np.max(np.abs(X[ok, 4:] - S[ok, 4:])) / wmax)
        if width > 1:
            L = _final(simulate(plants, ctrl, x0, t_final=T, dt=dt, save_every=n, lanes=width),
                       args.runs)
            gap_l = (np.max(np.abs(L[ok, :4] - S[ok, :4])),
                     np.max(np.abs(L[ok, 4:] - S[ok, 4:])) / wmax)
        else:
            gap_l = (float("nan"), float("nan"))
        print(f"{T:6g} {'yes' if same else 'NO':>10s} {gap_y[0]:23.2e} {gap_y[1]:13.2e} "
              f"{gap_l[0]:19.2e} {gap_l[1]:13.2e}")


if __name__ == "__main__":
    main()
