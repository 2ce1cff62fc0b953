"""Execution time of one step of an exported controller on this CPU, against its sample
period (2 ms at the rig's 500 Hz).

For each design, the C is exported (``underact.export.export_c``) and compiled with a timing
driver at ``-O2``; the engine's rig run from the plant's near-upright start gives the
encoder readings of 10 s (5000 samples), and the driver times every call of the step
function on them, ``--repeats`` times over, with ``clock_gettime(CLOCK_MONOTONIC)``, at
real-time priority (``chrt -f 50``) where the user may, as a rig's loop runs. It
prints the median, the 99.9th percentile and the worst call; the worst call includes the
host's preemptions (on a shared virtual machine, tens of ms now and then), so it also prints
the code's own worst case, the slowest sample of the fastest of the repeats, and the period
over it (the margin).

    python benchmarks/export_step.py [--designs hardware lqr] [--plant qube-servo-2]
"""

from __future__ import annotations

import argparse
import platform
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "%(p)s.h"

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

int main(int argc, char **argv) {
    static double t[100000];
    static long c[100000][2];
    int n = 0, r, i, repeats = argc > 1 ? atoi(argv[1]) : 5;
    double v, sink = 0.0;
    %(p)s_state s;
    while (n < 100000 && scanf("%%lf %%ld %%ld", &t[n], &c[n][0], &c[n][1]) == 3) n++;
    for (r = 0; r < repeats; r++) {
        %(p)s_init(&s);
        for (i = 0; i < n; i++) {
            double t0 = now();
            %(p)s_step(&s, t[i], c[i], &v);
            printf("%%.9g\n", now() - t0);
            sink += v;
        }
    }
    fprintf(stderr, "%%g\n", sink);
    return 0;
}
"""


def _bench(design: str, plant: str, repeats: int, tmp: Path, rt: bool) -> dict:
    from underact.controllers.files import make_controller
    from underact.export import export_c
    from underact.export.sil import encoder_counts
    from underact.export.verify import _engine_run
    from underact.loops import RigLoop
    from underact.registry import plant_entry

    ctrl = make_controller(design, plant)
    ex = export_c(ctrl, plant, RigLoop(), prefix="bench")
    d = tmp / design
    ex.write(d)
    (d / "timing.c").write_text(DRIVER % {"p": "bench"})
    exe = d / "timing"
    subprocess.run(["cc", "-std=c99", "-O2", str(d / "bench.c"), str(d / "timing.c"), "-lm",
                    "-o", str(exe)], check=True)
    r = _engine_run(ex, plant_entry(plant).scenario("near-upright").x0, 10.0)
    res = ex.parts.resolution
    samples = [(float(r.t[j]), *encoder_counts(r.x[j], res, j)) for j in range(len(r.t) - 1)]
    text = "".join(f"{t!r} {a} {b}\n" for t, a, b in samples)
    # as on a real-time target: SCHED_FIFO where this process may use it (else as it is)
    cmd = [str(exe), str(repeats)]
    if rt and shutil.which("chrt") and subprocess.run(["chrt", "-f", "50", "true"],
                                                      capture_output=True).returncode == 0:
        cmd = ["chrt", "-f", "50", *cmd]
    out = subprocess.run(cmd, input=text, capture_output=True, text=True,
                         check=True).stdout.split()
    dt = np.array([float(x) for x in out])
    # the code's own worst case: for each sample, the fastest of the repeats (a preemption
    # of this process or of the virtual machine hits one repeat, not all), then the slowest
    # sample
    per_sample = dt.reshape(repeats, len(samples)).min(axis=0)
    p = ex.parts
    return {"design": design, "calls": dt.size, "median": float(np.median(dt)),
            "p999": float(np.quantile(dt, 0.999)), "worst": float(dt.max()),
            "worst_best": float(per_sample.max()),
            "period": p.period, "law_evaluations": 1 + 4 * p.substeps}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--designs", nargs="+", default=["hardware", "tuned", "lqr"])
    ap.add_argument("--plant", default="qube-servo-2")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-rt", action="store_true",
                    help="time at the normal priority (default: SCHED_FIFO 50 via chrt, where "
                         "this user may; a real-time target's loop runs so)")
    a = ap.parse_args()
    cc = subprocess.run(["cc", "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    cpu = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                if ln.startswith("model name")), platform.machine()) if Path("/proc/cpuinfo").exists() \
        else platform.machine()
    print(f"CPU: {cpu}; {cc}, -O2; plant {a.plant}; "
          f"{'normal priority' if a.no_rt else 'SCHED_FIFO 50 where allowed'}")
    print(f"{'design':<10} {'calls':>7} {'median us':>10} {'p99.9 us':>9} {'worst us':>9} "
          f"{'worst of best us':>16} {'period/that':>11} {'law evals':>9}")
    with tempfile.TemporaryDirectory() as tmp:
        for design in a.designs:
            r = _bench(design, a.plant, a.repeats, Path(tmp), not a.no_rt)
            print(f"{r['design']:<10} {r['calls']:>7} {1e6 * r['median']:>10.1f} "
                  f"{1e6 * r['p999']:>9.1f} {1e6 * r['worst']:>9.1f} "
                  f"{1e6 * r['worst_best']:>16.1f} {r['period'] / r['worst_best']:>11.1f} "
                  f"{r['law_evaluations']:>9}")


if __name__ == "__main__":
    main()
