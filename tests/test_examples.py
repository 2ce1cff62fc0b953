"""The examples run as written and print their metrics."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(name: str) -> str:
    p = subprocess.run([sys.executable, str(ROOT / "examples" / name)], capture_output=True,
                       text=True, cwd=ROOT, timeout=600)
    assert p.returncode == 0, p.stderr
    return p.stdout


# a fresh process compiling its own kernels, 22-31 s: run by .ci/run among the slow checks
# (and the site's gallery runs the example too)
@pytest.mark.slow
def test_custom_controller_element_and_observer():
    out = _run("custom_controller.py")
    m = re.search(r"chain-pd \(this file\)\s+settled (\d+)/40", out)
    assert m and int(m.group(1)) >= 20  # a working controller, defined outside the package
    assert "median peak |theta|" in out and "with a 2 mN·m dead band" in out
    band = re.search(r"with a 2 mN·m dead band\s+settled (\d+)/8.*in the band ([0-9.]+)", out)
    assert band and float(band.group(2)) > 0  # the element acted and the observer saw it


@pytest.mark.slow  # likewise, 22-24 s
def test_custom_plant():
    out = _run("custom_plant.py")
    assert re.search(r"tuned finite-time\s+settled True", out)
    assert re.search(r"lqr\s+settled True", out)


@pytest.mark.slow
def test_hardware_sweep_finds_the_registered_hardware_poles():
    """The sweep that chose the `hardware` preset's gains, run again, picks them (QUBE)."""
    import underact as ua

    out = _run("hardware_sweep.py")
    m = re.search(r"best: p0 = ([0-9.]+), r = ([0-9.]+)", out)
    assert m
    p0, r = float(m.group(1)), float(m.group(2))
    want = ua.plant_entry("qube-servo-2").hardware_poles
    assert tuple(-p0 * r**k for k in (3, 2, 1, 0)) == pytest.approx(want)
