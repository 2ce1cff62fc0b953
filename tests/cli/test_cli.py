import json
import subprocess
import sys

import pytest

from underact.cli import main

RUN_KEYS = {"scenario", "controller", "settled", "settling_time_s", "peak_abs_u",
            "control_energy", "final_theta_hat_norm", "diverged", "divergence_time_s",
            "divergence_reason", "dt", "t_final"}


def test_reproduce_writes_outputs(tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["reproduce", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "paper-1" in text and "near-upright" in text and "divergence" in text
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) == {"version", "plant", "runs"}
    assert summary["plant"] == "qube-servo-2"
    assert len(summary["runs"]) == 6
    for run in summary["runs"]:
        assert set(run) == RUN_KEYS
        assert run["dt"] == 1e-4 and run["t_final"] == pytest.approx(10.0)
        if run["diverged"]:
            assert run["divergence_reason"] and run["settling_time_s"] is None
    by = {(r["scenario"], r["controller"]): r for r in summary["runs"]}
    assert by[("paper-1", "tuned")]["settled"] and by[("paper-1", "paper")]["diverged"]
    for name in ("fig2.png", "fig3.png", "fig4.png", "fig5.png", "finite_time.png"):
        assert (out / name).stat().st_size > 10_000
    cfgs = sorted(p.name for p in (out / "configs").iterdir())
    assert len(cfgs) == 6 and "paper-1_tuned.json" in cfgs
    cfg = json.loads((out / "configs" / "paper-1_tuned.json").read_text())
    assert cfg["config"]["controller"]["beta"] == pytest.approx([3, 12, 48, 192])
    # not measured is missing, never 0: the diverged paper run has no energy
    paper = by[("paper-1", "paper")]
    assert paper["control_energy"] is None and paper["final_theta_hat_norm"] is None


def test_run_one_and_rerun_config(tmp_path, capsys):
    assert main(["run", "near-upright", "--t-final", "2", "--out", str(tmp_path)]) == 0
    first = capsys.readouterr().out
    assert (tmp_path / "near-upright_tuned.npz").exists()
    assert main(["run", "--config", str(tmp_path / "near-upright_tuned.json")]) == 0
    assert capsys.readouterr().out.splitlines()[2] == first.splitlines()[2]


@pytest.mark.parametrize("argv,needle", [
    (["run", "paper-9"], "scenario: unknown scenario 'paper-9' for plant 'qube-servo-2'"),
    (["run", "paper-1", "--dt", "-1"], "--dt must be finite and > 0"),
    (["run", "paper-1", "--controller", "magic"], "unknown controller 'magic'"),
    (["compare", "paper-7"], "scenario: unknown scenario"),
    (["tune", "paper-1", "--u-max", "0"], "--u-max must be finite and > 0"),
    (["bench", "--runs", "0"], "--runs must be >= 1"),
    (["bench", "--lanes", "3"], "--lanes: must be 1 (scalar), 4 or 8"),
    (["reproduce", "--plant", "segway"], "invalid choice"),
    (["run", "paper-1", "--t-final", "abc"], "--t-final must be a number"),
    (["run"], "give a SCENARIO or --config"),
    (["montecarlo", "near-upright", "--rate", "400"], "--rate: options of --loop rig"),
    (["montecarlo", "near-upright", "--plant", "inertia-wheel", "--loop", "rig"],
     "names no motor or encoders"),
    (["montecarlo", "near-upright", "--loop", "rig", "--rate", "300"], "whole number"),
    (["run", "tilted", "--loop", "rig", "--u-max", "1"], "--u-max: not with --loop rig"),
    (["compare", "near-upright", "--loop", "rig", "--u-max", "1"],
     "--u-max: not with --loop rig"),
    (["compare", "near-upright", "--plant", "inertia-wheel", "--loop", "rig"],
     "names no motor or encoders"),
    (["analyze", "--plant", "inertia-wheel", "--loop", "rig"], "names no motor or encoders"),
    (["analyze", "--rate", "400"], "--rate: options of --loop rig"),
    (["tune", "near-upright", "--loop", "rig"], "tune needs --robust"),
    (["tune", "near-upright", "--loop", "rig", "--robust", "--u-max", "1"],
     "not with --loop rig"),
])
def test_bad_options_one_line_exit_2(argv, needle):
    p = subprocess.run([sys.executable, "-m", "underact.cli", *argv], capture_output=True,
                       text=True)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0]
    assert "Traceback" not in p.stderr


def test_help_documents_options():
    p = subprocess.run([sys.executable, "-m", "underact.cli", "run", "--help"],
                       capture_output=True, text=True)
    assert p.returncode == 0
    for opt in ("--controller", "--plant", "--dt", "--t-final", "--out", "--config"):
        assert opt in p.stdout
