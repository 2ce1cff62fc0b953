"""Engine benchmark: the compiled batch engine against a numpy batch RK4, SciPy solve_ivp
(RK45, LSODA) and python-control input_output_response, on one fixed closed loop, in one
process and one run. Same as ``underact bench``.

    python benchmarks/bench_engine.py [--runs 1000] [--t-final 10] [--json bench.json]
"""

import sys

from underact.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
