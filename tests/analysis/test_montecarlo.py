"""Monte Carlo studies: seeded, resumable, paired; intervals checked by hand."""

import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from underact.analysis.montecarlo import (
    MonteCarloSpec,
    draw_factors,
    paired_comparison,
    read_runs,
    run_montecarlo,
    summarize,
)
from underact.analysis.stats import wilson_interval
from underact.cli import main
from underact.errors import ConfigError

SPEC = dict(plant="qube-servo-2", scenario="near-upright", controllers=("tuned", "lqr"),
            runs=12, levels=(0.2,), seed=3, t_final=3.0, chunk=5)


def test_wilson_interval_by_hand():
    """k = 8 of n = 10, z = 1.959964: centre (k + z²/2)/(n + z²), half-width
    z sqrt(k(n-k)/n + z²/4)/(n + z²)."""
    z = 1.959963984540054
    k, n = 8, 10
    c = (k + z * z / 2) / (n + z * z)
    h = z * math.sqrt(k * (n - k) / n + z * z / 4) / (n + z * z)
    assert wilson_interval(k, n) == pytest.approx((c - h, c + h), rel=1e-9)


def test_draws_share_random_numbers_across_levels_and_chunks():
    f = ("m", "l")
    a = draw_factors(f, range(6), level=0.1, seed=1, n_total=6)
    b = draw_factors(f, range(6), level=0.2, seed=1, n_total=6)
    np.testing.assert_allclose(b - 1.0, 2.0 * (a - 1.0), rtol=1e-12)
    np.testing.assert_array_equal(draw_factors(f, [3, 4], level=0.1, seed=1, n_total=6), a[3:5])
    assert np.all(np.abs(a - 1) <= 0.1)
    assert not np.array_equal(a, draw_factors(f, range(6), level=0.1, seed=2, n_total=6))
    with pytest.raises(ConfigError, match="uncertainty"):
        draw_factors(f, range(200), level=0.9, seed=0, distribution="normal")


@pytest.mark.engine_path  # bit for bit on one path: .ci/run repeats it on each
def test_same_seed_same_table_and_resume(tmp_path):
    spec = MonteCarloSpec(**SPEC)
    paths = run_montecarlo(spec, tmp_path / "a")
    full = read_runs(tmp_path / "a")
    assert len(full) == 24 and len(paths) == 6
    assert full.groupby("controller")["run_id"].apply(list).tolist() == [list(range(12))] * 2
    run_montecarlo(spec, tmp_path / "b")
    pd.testing.assert_frame_equal(full, read_runs(tmp_path / "b"))
    # a lost chunk is run again, the others are kept: the table equals the full one
    paths[2].unlink()
    kept = paths[0].stat().st_mtime_ns
    run_montecarlo(spec, tmp_path / "a")
    assert paths[0].stat().st_mtime_ns == kept
    pd.testing.assert_frame_equal(full, read_runs(tmp_path / "a"))
    other = read_runs_seed(tmp_path / "c", seed=4)
    assert not np.array_equal(other["factor_m"].to_numpy(), full["factor_m"].to_numpy())
    with pytest.raises(ConfigError, match="another study"):
        run_montecarlo(MonteCarloSpec(**{**SPEC, "runs": 13}), tmp_path / "a")


def read_runs_seed(out, seed):
    run_montecarlo(MonteCarloSpec(**{**SPEC, "seed": seed}), out)
    return read_runs(out)


@pytest.mark.engine_path  # bit for bit on one path: .ci/run repeats it on each
def test_killed_study_resumes_without_duplicates(tmp_path):
    """A subprocess killed after its first chunks; the rerun completes it, and the table
    equals an uninterrupted run's with no duplicate rows."""
    code = ("import sys; from underact.cli import main; sys.exit(main(['montecarlo', "
            "'near-upright', '--runs', '12', '--chunk', '3', '--seed', '3', '--t-final', '3', "
            f"'--controller', 'lqr', '--quiet', '--out', {str(tmp_path / 'k')!r}]))")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    runs = tmp_path / "k" / "runs"
    for _ in range(600):
        if runs.exists() and len(list(runs.glob("*.parquet"))) >= 1:
            break
        p.poll()
        if p.returncode is not None:
            break
        import time

        time.sleep(0.1)
    p.kill()
    p.wait()
    for f in runs.glob("*.parquet"):  # whatever the kill left under a final name is whole
        assert len(pd.read_parquet(f)) == 3
    assert main(["montecarlo", "near-upright", "--runs", "12", "--chunk", "3", "--seed", "3",
                 "--t-final", "3", "--controller", "lqr", "--quiet", "--out",
                 str(tmp_path / "k")]) == 0
    assert main(["montecarlo", "near-upright", "--runs", "12", "--chunk", "12", "--seed", "3",
                 "--t-final", "3", "--controller", "lqr", "--quiet", "--out",
                 str(tmp_path / "u")]) == 0
    a, b = read_runs(tmp_path / "k"), read_runs(tmp_path / "u")
    assert len(a) == 12 and not a["run_id"].duplicated().any()
    cols = ["run_id", "settled", "diverged", "settling_time_s", "peak_abs_u", "control_energy",
            "factor_m", "factor_L"]
    pd.testing.assert_frame_equal(a[cols], b[cols])


def test_summary_and_paired_comparison():
    df = pd.DataFrame({"level": 0.2, "run_id": list(range(10)) * 2,
                       "controller": ["a"] * 10 + ["b"] * 10,
                       "settled": [True] * 9 + [False] + [True] * 2 + [False] * 8,
                       "diverged": [False] * 10 + [False] * 2 + [True] * 8,
                       "settling_time_s": [1.0] * 20, "peak_abs_u": [0.5] * 20})
    s = summarize(df, order=("a", "b"))
    assert [r["controller"] for r in s] == ["a", "b"]
    assert s[0]["settled"] == 9 and s[1]["diverged"] == 8
    assert (s[0]["wilson_low"], s[0]["wilson_high"]) == pytest.approx(wilson_interval(9, 10))
    p = paired_comparison(df, "a", "b", 0.2)
    # discordant: runs 2-8 only a (7), none only b: exact two-sided p = 2 / 2^7
    assert p["a_only"] == 7 and p["b_only"] == 0
    assert p["p_value"] == pytest.approx(2 / 2**7) and p["significant"]


@pytest.mark.parametrize("argv,option", [
    (["montecarlo", "upside-down"], "upside-down"),
    (["montecarlo", "near-upright", "--runs", "0"], "--runs"),
    (["montecarlo", "near-upright", "--uncertainty", "1.0"], "--uncertainty"),
    (["montecarlo", "near-upright", "--controller", "pid"], "pid"),
])
def test_bad_input(tmp_path, capsys, argv, option):
    out = tmp_path / "mc"
    try:
        rc = main([*argv, "--out", str(out)])
    except SystemExit as exc:
        rc = exc.code
    assert rc == 2 and option in capsys.readouterr().err
    assert not out.exists()


def test_cli_writes_summary_and_figure(tmp_path, capsys):
    out = tmp_path / "mc"
    assert main(["montecarlo", "near-upright", "--runs", "8", "--t-final", "3",
                 "--uncertainty", "0.1", "0.3", "--quiet", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "McNemar" in text and "tuned" in text and "lqr" in text
    assert (out / "montecarlo.png").stat().st_size > 10_000
    assert (out / "manifest.json").exists() and (out / "summary.json").exists()
    df = pd.read_parquet(out / "runs")
    assert len(df) == 2 * 2 * 8 and set(df["level"]) == {0.1, 0.3}


@pytest.mark.engine_path  # bit for bit on one path: .ci/run repeats it on each
def test_a_row_reruns_from_its_own_config(tmp_path):
    """A row replayed by `underact rerun` in another process equals the stored metrics bit
    for bit, when the process that wrote the study loaded its kernel from the cache (the
    first process in an empty cache is the documented exception, docs/numerics.md)."""
    import os

    env = {**os.environ, "UNDERACT_CACHE_DIR": str(tmp_path / "cache")}
    study = ["montecarlo", "paper-1", "--runs", "4", "--t-final", "2", "--controller", "tuned",
             "--quiet"]

    def cli(*args):
        return subprocess.run([sys.executable, "-m", "underact.cli", *args], env=env,
                              capture_output=True, text=True)

    assert cli(*study, "--out", str(tmp_path / "first")).returncode == 0  # compiles
    assert cli(*study, "--out", str(tmp_path / "mc")).returncode == 0  # loads from cache
    r = cli("rerun", str(tmp_path / "mc"), "2")
    assert r.returncode == 0, r.stderr
    assert "bit for bit" in r.stdout and " NO" not in r.stdout
    bad = cli("rerun", str(tmp_path / "mc"), "9")
    assert bad.returncode == 2 and "run ids 0..3" in bad.stderr


@pytest.mark.slow  # 40 s (a local cluster): .ci/run runs it under each engine path
@pytest.mark.engine_path  # bit for bit on one path: .ci/run repeats it on each
def test_dask_local_cluster_equals_local_run(tmp_path):
    """A real LocalCluster with two worker processes computes the same table, row for row,
    as the local run. Both load the kernel from the same warm cache (a subprocess compiles
    it first), so they agree bit for bit (docs/numerics.md)."""
    import os

    distributed = pytest.importorskip("dask.distributed")
    env = {**os.environ, "UNDERACT_CACHE_DIR": str(tmp_path / "cache")}
    study = ["montecarlo", "paper-1", "--runs", "9", "--chunk", "2", "--t-final", "1.5",
             "--seed", "5", "--x0-spread", "0.02", "--disturbance", "0:0.1", "--quiet"]

    def cli(*args):
        return subprocess.run([sys.executable, "-m", "underact.cli", *args], env=env,
                              capture_output=True, text=True)

    assert cli(*study, "--runs", "1", "--out", str(tmp_path / "warm")).returncode == 0
    r = cli(*study, "--out", str(tmp_path / "local"))
    assert r.returncode == 0, r.stderr
    old = os.environ.get("UNDERACT_CACHE_DIR")
    os.environ["UNDERACT_CACHE_DIR"] = env["UNDERACT_CACHE_DIR"]  # the workers inherit it
    try:
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      dashboard_address=None) as cluster:
            r = cli(*study, "--scheduler", cluster.scheduler_address, "--out",
                    str(tmp_path / "dask"))
    finally:
        if old is None:
            del os.environ["UNDERACT_CACHE_DIR"]
        else:
            os.environ["UNDERACT_CACHE_DIR"] = old
    assert r.returncode == 0, r.stderr
    a, b = read_runs(tmp_path / "local"), read_runs(tmp_path / "dask")
    assert len(a) == 18 and not b.duplicated(["controller", "run_id"]).any()
    pd.testing.assert_frame_equal(a, b)
    # the options drew initial states and disturbances, the same for both controllers
    x0 = np.vstack(a["x0"].to_numpy())
    assert np.ptp(x0[:, 2]) > 0 and np.all(np.abs(x0[:, 2] - np.pi / 3) <= 0.02 + 1e-15)
    amp = a["disturbance_amplitude"].to_numpy()
    assert np.ptp(amp) > 0
    g = a.groupby("controller")
    np.testing.assert_array_equal(*[v.to_numpy() for _, v in g["disturbance_amplitude"]])


def test_unreachable_scheduler_is_a_one_line_error(tmp_path, capsys):
    out = tmp_path / "mc"
    rc = main(["montecarlo", "near-upright", "--runs", "2", "--scheduler", "tcp://127.0.0.1:9",
               "--quiet", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "--scheduler" in err and "127.0.0.1:9" in err
    assert not out.exists()


def test_a_half_written_part_does_not_break_reading_the_store(tmp_path):
    """A process killed inside write_parquet_atomic leaves its temporary file behind; the
    directory must still read (the temporary name is one pyarrow skips)."""
    from underact.analysis.montecarlo import temporary_name, write_parquet_atomic

    runs = tmp_path / "runs"
    runs.mkdir()
    write_parquet_atomic(pd.DataFrame({"run_id": [0, 1]}), runs / "part-l00-c00-00000.parquet")
    assert [p.name for p in runs.iterdir()] == ["part-l00-c00-00000.parquet"]
    # what a kill between the write and the rename leaves: the temporary name, half a file
    temporary_name(runs / "part-l00-c00-00001.parquet").write_bytes(b"PAR1")
    assert list(pd.read_parquet(runs)["run_id"]) == [0, 1]
