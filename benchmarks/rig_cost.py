"""What a rig study costs beside an ideal one of the same size.

    python benchmarks/rig_cost.py [--plant qube-servo-2] [--scenario near-upright]
                                  [--runs 200] [--controller lqr] [--seed 7]

Runs the same Monte Carlo study (the same draws, controller, horizon and engine path) in
``--loop ideal`` and ``--loop rig``, each once to compile (or load) its kernel and once
timed, in this one process, and prints both wall times and their ratio. Each study is
timed twice: with its early exit (the default: in the ideal loop a run stops once settled,
on the rig once its pendulum has stayed within 0.01 rad for 2 s, balanced) and with every
run to the horizon, so the ratio of the engine alone is beside the ratio a user sees.
"""

import argparse
import tempfile
import time

from underact.analysis.montecarlo import MonteCarloSpec, run_montecarlo


def timed(spec: MonteCarloSpec) -> float:
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        run_montecarlo(spec, d)
        return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--plant", default="qube-servo-2")
    ap.add_argument("--scenario", default="near-upright")
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--controller", default="lqr")
    ap.add_argument("--seed", type=int, default=7)
    a = ap.parse_args()
    base = {"plant": a.plant, "scenario": a.scenario, "controllers": (a.controller,),
            "levels": (0.2,), "seed": a.seed}
    specs = {"ideal, early exit": MonteCarloSpec(runs=a.runs, loop="ideal", **base),
             "ideal, to the horizon": MonteCarloSpec(runs=a.runs, loop="ideal",
                                                     early_exit=False, **base),
             "rig, early exit": MonteCarloSpec(runs=a.runs, loop="rig", **base),
             "rig, to the horizon": MonteCarloSpec(runs=a.runs, loop="rig", early_exit=False,
                                                   **base)}
    for spec in specs.values():  # compile or load every kernel first: not timed
        timed(MonteCarloSpec(**{**spec.to_dict(), "runs": 4, "chunk": 4,
                                "controllers": spec.controllers, "levels": spec.levels,
                                "x0_spread": (), "lanes": None}))
    wall = {k: timed(s) for k, s in specs.items()}
    print(f"{a.plant} {a.scenario}, {a.runs} runs of {a.controller}, seed {a.seed}")
    for k, w in wall.items():
        print(f"  {k:24s} {w:7.1f} s")
    for mode in ("early exit", "to the horizon"):
        print(f"rig / ideal ({mode}): {wall[f'rig, {mode}'] / wall[f'ideal, {mode}']:.2f}x")


if __name__ == "__main__":
    main()
