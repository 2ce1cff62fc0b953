"""Guards of the CLI: nothing is ignored, nothing half-written, unstable gains are named."""

import dataclasses
import re

import pytest

from underact import cli
from underact.cli import main


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    out = tmp_path_factory.mktemp("saved")
    assert main(["run", "near-upright", "--t-final", "0.05", "--out", str(out)]) == 0
    (cfg,) = [p for p in out.glob("*.json")]
    return cfg


@pytest.mark.parametrize("extra,named", [(["near-upright"], "SCENARIO"),
                                         (["--dt", "2e-4"], "--dt"),
                                         (["--t-final", "1"], "--t-final"),
                                         (["--controller", "lqr"], "--controller"),
                                         (["--u-max", "0.05"], "--u-max"),
                                         # given, though equal to its default: still refused
                                         (["--dt", "1e-4"], "--dt"),
                                         (["--plant", "qube-servo-2"], "--plant"),
                                         (["--loop", "ideal"], "--loop"),
                                         (["--rate", "500"], "--rate"),
                                         (["--physics", "underact"], "--physics")])
def test_config_refuses_options_it_would_ignore(saved, capsys, extra, named):
    assert main(["run", "--config", str(saved), *extra]) == 2
    err = capsys.readouterr().err
    assert named in err and "replays a saved run exactly" in err


def test_config_replays(saved, capsys):
    assert main(["run", "--config", str(saved)]) == 0
    assert "near-upright" in capsys.readouterr().out


@pytest.mark.parametrize("content,message", [('[1, 2]', "not a run configuration"),
                                             ('{"runs": []}', "not a run configuration"),
                                             (b"\x7fELF\x02\x01\xd0\xff", "not a text"),
                                             ("{not json", "cannot read")])
def test_config_that_is_not_a_run(tmp_path, capsys, content, message):
    f = tmp_path / "c.json"
    f.write_bytes(content if isinstance(content, bytes) else content.encode())
    assert main(["run", "--config", str(f)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


@pytest.mark.parametrize("argv", [["compare", "--controller", "nope"],
                                  ["reproduce", "--controller", "nope.toml"],
                                  ["analyze", "--controller", "nope"]])
def test_no_output_folder_after_a_validation_error(tmp_path, argv):
    out = tmp_path / "out"
    assert main([*argv, "--out", str(out)]) == 2
    assert not out.exists()


def test_tune_does_not_overwrite_without_force(tmp_path, capsys):
    out = tmp_path / "d.toml"
    out.write_text("keep me")
    assert main(["tune", "near-upright", "--budget", "1", "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err and out.read_text() == "keep me"
    assert main(["tune", "near-upright", "--budget", "1", "--t-final", "2", "--out", str(out),
                 "--force"]) == 0
    assert out.read_text().startswith("[controller]")


def test_unstable_gains_are_named(capsys):
    assert main(["run", "near-upright", "--controller", "paper", "--t-final", "0.01"]) == 0
    err = capsys.readouterr().err
    assert "paper" in err and "not Hurwitz" in err and "beta_3 > beta_1 fails" in err
    assert main(["run", "near-upright", "--t-final", "0.01"]) == 0
    assert "Hurwitz" not in capsys.readouterr().err


def test_interrupt_exits_130_with_one_line(monkeypatch, capsys):
    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setitem(cli.COMMANDS, "list", dataclasses.replace(cli.COMMANDS["list"], handler=interrupted))
    assert main(["list"]) == 130
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "interrupted" in err and "Traceback" not in err


def test_short_horizon_gets_a_hint(capsys):
    assert main(["run", "near-upright", "--t-final", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "not longer than the 1 s" in out
    assert main(["run", "near-upright", "--t-final", "3"]) == 0
    assert "not longer than" not in capsys.readouterr().out


def test_bench_quick_is_small(monkeypatch):
    """--quick sets a smoke-sized benchmark (the numbers themselves are not asserted)."""
    seen = {}

    def fake(**kw):
        seen.update(kw)
        raise KeyboardInterrupt  # stop before any work

    monkeypatch.setattr("underact.bench.run_benchmark", fake)
    assert main(["bench", "--quick"]) == 130
    assert seen["runs"] == 20 and seen["t_final"] == 1.0 and seen["wall_cap"] == 1.5
    assert seen["memory"] is False and seen["envs"] == (64,)


@pytest.mark.slow  # 40 s: .ci/run runs it after the default test run
def test_bench_runs_end_to_end(capsys):
    """The command itself, not a stand-in: a tiny benchmark prints its table and ratio
    (it once failed at its first line on a renamed helper, which the test above cannot see)."""
    assert main(["bench", "--runs", "4", "--t-final", "0.02", "--wall-cap", "0.2", "--warm",
                 "--envs", "8"]) == 0
    out = capsys.readouterr().out
    for method in ("engine-scalar", "engine-single", "yardstick", "numpy-batch",
                   "solve_ivp-RK45", "python-control"):
        assert re.search(rf"^{method}\s+[0-9.]+\s", out, re.M), method
    for env_id in ("RotaryPendulum", "CartPole"):
        assert re.search(rf"^environment underact/{env_id}-v0 x 8: [0-9.e+]+ env-steps/s", out,
                         re.M), env_id
    assert re.search(r"^against the yardstick \(plain numba, the same loop\): .*"
                     r"engine-scalar [0-9.]+x", out, re.M)


def test_interrupted_compare_keeps_the_complete_runs(tmp_path, monkeypatch, capsys):
    """Ctrl-C after two runs: exit 130, one line, and the two runs are in compare.csv."""
    import underact.analysis.compare as cmp

    real = cmp.run_scenario
    calls = {"n": 0}

    def flaky(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(cmp, "run_scenario", flaky)
    out = tmp_path / "cmp"
    rc = main(["compare", "near-upright", "--plant", "qube-servo-2", "--t-final", "0.5",
               "--out", str(out)])
    assert rc == 130
    err = [ln for ln in capsys.readouterr().err.splitlines() if "Hurwitz" not in ln]
    assert len(err) == 1 and "2 complete runs" in err[0]  # besides the paper's gain warning
    lines = (out / "compare.csv").read_text().strip().splitlines()
    assert len(lines) == 1 + 2


def test_an_option_given_at_its_default_counts_as_given(capsys):
    # the sentinel default, not a comparison with the default's value, decides
    assert main(["montecarlo", "near-upright", "--rate", "500", "--delay", "0"]) == 2
    assert "--rate, --delay: options of --loop rig" in capsys.readouterr().err
    args = cli._common.resolve_defaults(cli.build_parser().parse_args(
        ["montecarlo", "near-upright", "--seed", "0"]))
    assert "seed" in args.given and "dt" not in args.given
    assert args.dt == 1e-4 and type(args.dt) is float and args.seed == 0


def test_each_command_declares_its_options_beside_its_handler(capsys):
    assert set(cli.COMMANDS) == set(cli.ORDER)
    for c in cli.COMMANDS.values():
        assert c.options.__module__ == c.handler.__module__, c.name
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    out = capsys.readouterr().out
    assert "(default: 0.0001)" in out and "(default: qube-servo-2)" in out


def test_a_reader_that_stops_early_gets_no_error():
    """``underact list | head -1``: the closed pipe ends the command quietly (status 141, as
    a process killed by SIGPIPE), not with an error line on stderr."""
    import os
    import subprocess
    import sys

    r, w = os.pipe()
    os.close(r)  # the reader has stopped before the first line
    p = subprocess.run([sys.executable, "-m", "underact", "list"], stdout=w,
                       stderr=subprocess.PIPE, timeout=120)
    os.close(w)
    assert p.returncode == 141
    assert p.stderr.decode() == ""
