"""What a re-run reproduces (docs/numerics.md): every process that loads the kernel from the
cache agrees bit for bit; the one that compiled it differs only in the last bits."""

import json
import os
import subprocess
import sys

import pytest


def _run(args, env, cwd):
    return subprocess.run([sys.executable, "-m", "underact.cli", *args], env=env, cwd=cwd,
                          capture_output=True, text=True, check=True)


@pytest.mark.engine_path
def test_saved_run_and_its_reruns(tmp_path):
    env = {**os.environ, "UNDERACT_CACHE_DIR": str(tmp_path / "cache")}
    _run(["run", "near-upright", "--t-final", "3", "--out", str(tmp_path / "a")], env, tmp_path)
    cfg = tmp_path / "a" / "near-upright_tuned.json"
    _run(["run", "--config", str(cfg), "--out", str(tmp_path / "b")], env, tmp_path)
    _run(["run", "--config", str(cfg), "--out", str(tmp_path / "c")], env, tmp_path)
    m = {k: json.loads((tmp_path / k / "near-upright_tuned.json").read_text())["metrics"]
         for k in "abc"}
    assert m["b"] == m["c"]  # cached processes: bit for bit
    for key in ("control_energy", "ise_theta", "ise_phi", "residual_theta", "residual_phi"):
        assert m["a"][key] == pytest.approx(m["b"][key], rel=1e-8), key
    assert m["a"]["settled"] == m["b"]["settled"]
    assert m["a"]["settling_time_s"] == m["b"]["settling_time_s"]
