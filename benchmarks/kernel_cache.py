"""First-compile and cache-load time of the generated kernel, per combination of parts.

For each combination and each engine path (the scalar path on one run, the lane path on a
batch of one vector's width), a fresh process with an empty cache (kernel files and numba's
cache of the parts) times its first ``simulate`` call of one step: generation, import and
compilation. A second fresh process with that cache times the same call: the cache load.
Then ``underact run near-upright`` in a new process, with a warm cache, is timed end to end.

    python benchmarks/kernel_cache.py
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

COMBINATIONS = {
    "rotary pendulum, tuned finite-time": "ctrl = mk('tuned'); els = ()",
    "rotary pendulum, lqr": "ctrl = mk('lqr'); els = ()",
    "rotary pendulum, sliding-mode": "ctrl = mk('sliding-mode'); els = ()",
    "rotary pendulum, tuned + saturation": "ctrl = Saturated(mk('tuned'), 0.05); els = ()",
    "rotary pendulum, tuned + zero-order hold": "ctrl = mk('tuned'); els = (ZeroOrderHold(2e-3),)",
    "rotary pendulum, open loop": "ctrl = None; els = ()",
    "cart-pole, tuned finite-time": "ctrl = mk('tuned', 'cart-pole'); els = ()",
}
SETUP = """
import time
t0 = time.perf_counter()
import underact as ua
from underact.controllers import Saturated
from underact.controllers.files import make_controller
from underact.elements.zero_order_hold import ZeroOrderHold
def mk(name, plant='qube-servo-2'):
    return make_controller(name, plant)
plant = 'cart-pole' if 'cart-pole' in {label!r} else 'qube-servo-2'
{combo}
nominal = ua.plant_params(plant)
plants = ua.random_plants(nominal, {runs}, seed=0)
t1 = time.perf_counter()
ua.simulate(plants, ctrl, [0.0, 0.0, 0.1, 0.0], elements=els, t_final=1e-4, lanes={lanes})
print(time.perf_counter() - t1)
"""


def _run(code: str, cache: Path) -> float:
    env = dict(os.environ, UNDERACT_CACHE_DIR=str(cache), NUMBA_CACHE_DIR=str(cache / "numba"))
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       check=True)
    return float(p.stdout.strip().splitlines()[-1])


def main() -> None:
    from underact.simulation.lanes import lane_support

    support = lane_support()
    paths = [("scalar", 1, 1)] + ([("lanes", support.width, support.width)]
                                  if support.available else [])
    print(f"{'combination':44s} {'path':>7s} {'first compile (s)':>18s} {'cache load (s)':>15s}")
    with tempfile.TemporaryDirectory() as tmp:
        for i, (label, combo) in enumerate(COMBINATIONS.items()):
            for path, lanes, runs in paths:
                cache = Path(tmp) / f"c{i}{path}"
                code = SETUP.format(label=label, combo=combo, lanes=lanes, runs=runs)
                first = _run(code, cache)
                load = _run(code, cache)
                print(f"{label:44s} {path:>7s} {first:18.2f} {load:15.2f}", flush=True)
        cache = Path(tmp) / "cli"
        env = dict(os.environ, UNDERACT_CACHE_DIR=str(cache),
                   NUMBA_CACHE_DIR=str(cache / "numba"))
        cmd = [sys.executable, "-m", "underact.cli", "run", "near-upright", "--no-progress"]
        walls = []
        for _ in range(2):
            t0 = time.perf_counter()
            subprocess.run(cmd, env=env, capture_output=True, check=True)
            walls.append(time.perf_counter() - t0)
        print(f"'underact run near-upright' in a new process: {walls[0]:.2f} s with an empty "
              f"cache, {walls[1]:.2f} s once cached")


if __name__ == "__main__":
    main()
