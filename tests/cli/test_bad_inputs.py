"""Bad command-line input: exit 2, one line on stderr naming the option, nothing written."""

import pytest

from underact.cli import main

CASES = [
    # a negative number is read as the option's value, so the range is what the user sees
    (["run", "near-upright", "--dt", "-1e-4"], "--dt must be finite and > 0, got '-1e-4'"),
    (["run", "near-upright", "--t-final", "-2"], "--t-final must be finite and > 0"),
    (["run", "near-upright", "--dt", "nan"], "--dt"),
    (["run", "upside-down"], "upside-down"),
    (["run", "near-upright", "--controller", "pid"], "pid"),
    (["tune", "near-upright", "--seed", "-1"], "--seed must be an integer >= 0"),
    (["tune", "near-upright", "--uncertainty", "-0.1", "--robust"], "--uncertainty"),
    (["tune", "near-upright", "--budget", "0"], "--budget"),
    (["tune", "near-upright", "--a-estimator", "-50"], "--a-estimator"),
    (["analyze", "--seed", "-3"], "--seed"),
    (["analyze", "--plants", "0"], "--plants"),
    (["analyze", "--uncertainty", "1.5"], "--uncertainty"),
    (["analyze", "--plant", "segway"], "--plant"),
    (["bench", "--seed", "-2"], "--seed"),
]


@pytest.mark.parametrize("argv,option", CASES, ids=[" ".join(c[0]) for c in CASES])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, argv, option):
    out = tmp_path / "out"
    try:
        rc = main([*argv, "--out", str(out)] if argv[0] != "bench" else argv)
    except SystemExit as exc:  # argparse's own one-line error
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2, err
    assert option in err
    assert err.strip().count("\n") == 0 and "Traceback" not in err
    assert not out.exists()
