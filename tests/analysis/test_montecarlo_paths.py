"""A Monte Carlo study keeps its engine path: recorded in the manifest, kept on a resume,
refused in one line where a machine (or a Dask worker) lacks it, and `underact rerun` of a row
whose path this machine lacks compares within the cross-path tolerances. The machines are
played by processes with UNDERACT_LANES forced: 1 is a CPU without lanes."""

import json
import os
import subprocess
import sys

import pandas as pd
import pytest

from underact.simulation.lanes import lane_support

pytestmark = [pytest.mark.engine_path,
              pytest.mark.slow,  # 75 s of fresh processes: .ci/run runs it on each lane path
              pytest.mark.skipif(4 not in lane_support().widths,
                                 reason="needs the 4-wide lane path (AVX2) beside the scalar one")]

STUDY = ["montecarlo", "near-upright", "--runs", "8", "--chunk", "4", "--t-final", "1",
         "--controller", "tuned", "--quiet"]
CHUNK = "part-l00-c00-00001.parquet"


@pytest.fixture(scope="module")
def cli(tmp_path_factory):
    """`underact` in a fresh process on a private kernel cache, warmed on both paths first
    (the process that compiles a kernel differs from later ones in the last bits)."""
    cache = tmp_path_factory.mktemp("cache")
    base = {k: v for k, v in os.environ.items() if k != "UNDERACT_LANES"}

    def run(*args, lanes=None):
        env = {**base, "UNDERACT_CACHE_DIR": str(cache)}
        if lanes is not None:
            env["UNDERACT_LANES"] = str(lanes)
        return subprocess.run([sys.executable, "-m", "underact.cli", *args], env=env,
                              capture_output=True, text=True)

    warm = tmp_path_factory.mktemp("warm")
    for lanes in (1, 4):
        assert run(*STUDY, "--out", str(warm / str(lanes)), lanes=lanes).returncode == 0
    return run


def _manifest(out):
    return json.loads((out / "manifest.json").read_text())


def test_a_study_started_on_the_scalar_path_resumes_on_it_bit_for_bit(cli, tmp_path):
    out = tmp_path / "mc"
    r = cli(*STUDY, "--out", str(out), lanes=1)  # a machine without lanes starts it
    assert r.returncode == 0, r.stderr
    assert "engine path of every chunk: scalar" in r.stdout
    m = _manifest(out)
    assert m["spec"]["lanes"] == 1
    assert {c["isa"] for c in m["chunks"].values()} == {"scalar"} and len(m["chunks"]) == 2
    before = pd.read_parquet(out / "runs" / CHUNK)
    (out / "runs" / CHUNK).unlink()
    r = cli(*STUDY, "--out", str(out))  # resumed where the lanes run: still the scalar path
    assert r.returncode == 0, r.stderr
    after = pd.read_parquet(out / "runs" / CHUNK)
    assert list(after["engine_lanes"]) == [1] * 4
    pd.testing.assert_frame_equal(before.drop(columns=["engine_host"]),
                                  after.drop(columns=["engine_host"]))
    assert _manifest(out)["chunks"][CHUNK]["lanes"] == 1


def test_a_path_this_machine_lacks_is_refused_and_rerun_compares_within_tolerance(cli, tmp_path):
    out = tmp_path / "mc"
    r = cli(*STUDY, "--out", str(out), lanes=4)  # an AVX2 machine starts it (4 runs a vector)
    assert r.returncode == 0, r.stderr
    assert _manifest(out)["spec"]["lanes"] == 4
    (out / "runs" / CHUNK).unlink()
    manifest = (out / "manifest.json").read_text()
    r = cli(*STUDY, "--out", str(out), lanes=1)  # a machine without lanes resumes it
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--lanes" in lines[0] and "4 runs per vector (AVX2)" in lines[0]
    assert not (out / "runs" / CHUNK).exists()
    assert (out / "manifest.json").read_text() == manifest  # nothing written
    # the option that chooses: another path is another study, refused on this folder
    r = cli(*STUDY, "--out", str(out), "--lanes", "1", lanes=1)
    assert r.returncode == 2 and "resume it without --lanes" in r.stderr
    # a row of the 4-wide path re-run where only the scalar path runs
    r = cli("rerun", str(out), "2", lanes=1)
    assert r.returncode == 0, r.stderr
    assert "cannot run the row's engine path (AVX2" in r.stdout
    assert "within the cross-path tolerances" in r.stdout and " NO" not in r.stdout
    assert "bit for bit" in r.stdout  # "... not bit for bit": said, not claimed
    assert "agrees with the stored row within" in r.stdout


def test_dask_workers_without_the_studys_path_are_refused(tmp_path):
    """A cluster whose worker cannot run the study's recorded path: one error naming
    --lanes, before any chunk is written."""
    from dask.distributed import Client, LocalCluster

    from underact.analysis.montecarlo import MonteCarloSpec, run_montecarlo
    from underact.errors import ConfigError

    spec = MonteCarloSpec(plant="qube-servo-2", scenario="near-upright", controllers=("lqr",),
                          runs=4, levels=(0.2,), t_final=0.2, chunk=4, lanes=4)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                      env={"UNDERACT_LANES": "1"}) as cluster, Client(cluster) as client:
        with pytest.raises(ConfigError, match=r"--lanes: .*4 runs per vector \(AVX2\), which "
                                              r"this worker .* cannot run"):
            run_montecarlo(spec, tmp_path / "mc", scheduler=client)
    assert not list((tmp_path / "mc" / "runs").glob("part-*.parquet"))
