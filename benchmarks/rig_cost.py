"""What a rig study costs beside an ideal one of the same size.

    python benchmarks/rig_cost.py [--plant qube-servo-2] [--scenario near-upright]
                                  [--runs 200] [--controller lqr] [--seed 7]

Runs the same Monte Carlo study (the same draws, controller, horizon and engine path) in
``--loop ideal`` and ``--loop rig``, each once to compile (or load) its kernel and once
timed, in this one process, and prints both wall times and their ratio. Each study is
timed twice: with the ideal loop's early exit (its default: a run stops once settled) and
with every run to the horizon (the rig always runs to the horizon: ``balanced`` is judged
over the last second), so the ratio of the engine alone is beside the ratio a user sees.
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
             "rig": MonteCarloSpec(runs=a.runs, loop="rig", **base)}
    for spec in specs.values():  # compile or load every kernel first: not timed
        timed(MonteCarloSpec(**{**spec.to_dict(), "runs": 4, "chunk": 4,
                                "controllers": spec.controllers, "levels": spec.levels,
                                "x0_spread": (), "lanes": None}))
    wall = {k: timed(s) for k, s in specs.items()}
    print(f"{a.plant} {a.scenario}, {a.runs} runs of {a.controller}, seed {a.seed}")
    for k, w in wall.items():
        print(f"  {k:24s} {w:7.1f} s")
    print(f"rig / ideal (early exit):    {wall['rig'] / wall['ideal, early exit']:.2f}x")
    print(f"rig / ideal (to the horizon): {wall['rig'] / wall['ideal, to the horizon']:.2f}x")


if __name__ == "__main__":
    main()
