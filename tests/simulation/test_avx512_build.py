"""The AVX-512 path's machine code, built on every x86-64 Linux machine, AVX2 ones included.

Most CPUs that run the tests lack AVX-512, so the 8-wide path's own code (libmvec's
``_ZGVeN8v_*`` functions, LLVM's masked store, one 8-wide vector per block) would go
uncompiled there. Here a fresh process compiles the benchmark loop's lane kernel for a
Skylake-AVX512 target (numba's ``NUMBA_CPU_NAME``) and reads its assembly; nothing of it
runs, so this says the path builds into 8-wide code, not that its results are right (that
is ``UNDERACT_LANES=8 python -m pytest -m engine_path`` on an AVX-512 CPU)."""

import json
import os
import subprocess
import sys

import pytest

from underact.simulation.lanes import MATH_FUNCTIONS, _libmvec_support, _variant

SCRIPT = r'''
import json, re
import numba
from underact.simulation import lanes as L
# what lane_support() finds on an AVX-512 CPU (this one may lack it: the code only compiles)
L._SUPPORT = L._libmvec_support(8)
assert L._SUPPORT.widths == (4, 8), L._SUPPORT.reason
from underact.bench import _setup
from underact.simulation import kernel as K
from underact.simulation.simulate import simulate

class Captured(Exception):
    pass

got = {}
def capture(lk):
    def run(*args):
        got["kernel"], got["args"] = lk, args
        raise Captured  # before any of the 8-wide code runs
    return run

_, ctrl, plants, x0 = _setup(8, 0)
K.LANE_RUNNER = capture
try:
    simulate(plants, ctrl, x0, t_final=2e-4, dt=1e-4, lanes=8)
except Captured:
    pass
lk = got["kernel"]
lk.run_lanes.compile(tuple(numba.typeof(a) for a in got["args"]))
asm = "\n".join(lk.run_lanes.inspect_asm().values())
print(json.dumps({
    "cpu": numba.config.CPU_NAME, "block": lk.width,
    "calls": sorted(set(re.findall(r"_ZGV\w+", asm))),
    "zmm": len(re.findall(r"^\s+v\w+\s.*%zmm", asm, re.M)),
    "ymm": len(re.findall(r"^\s+v\w+\s.*%ymm", asm, re.M)),
    "masked_stores": len(re.findall(r"^\s+vmovupd\s+%zmm\d+, [^\n]*\{%k\d\}", asm, re.M)),
    "vmaskmov": len(re.findall(r"vmaskmovpd", asm)),
}))
'''


@pytest.mark.slow
@pytest.mark.skipif(not _libmvec_support(8).available,
                    reason="needs glibc's libmvec with its AVX-512 functions (x86-64 Linux)")
def test_the_avx512_path_compiles_to_8_wide_code_on_every_machine(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "UNDERACT_LANES"}
    env.update(NUMBA_CPU_NAME="skylake-avx512", NUMBA_CPU_FEATURES="",
               UNDERACT_CACHE_DIR=str(tmp_path))
    proc = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["cpu"] == "skylake-avx512" and got["block"] == 8
    # the loop's math (the law's exp and log, the normal form's sin, cos and atanh, this as
    # log1p) from libmvec's AVX-512 variants, none from the AVX2 ones
    used = {"exp", "log", "log1p", "sin", "cos"}
    assert set(got["calls"]) == {_variant("e", 8, n) for n in used}, got["calls"]
    assert all(MATH_FUNCTIONS[n] == 1 for n in used)
    # the arithmetic on 8-wide registers, the lanes of a mask written by masked stores
    # (AVX2's vmaskmovpd nowhere, nor its blend's 4-wide halves as the bulk of the code)
    assert got["zmm"] > 1000 and got["zmm"] > 4 * got["ymm"], got
    assert got["masked_stores"] > 50 and got["vmaskmov"] == 0, got
