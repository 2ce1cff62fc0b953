"""Hand-written controller files: every wrong, missing or unknown field is one line naming it.

Each case is run through the CLI (`underact run near-upright --controller FILE`): exit 2, a
single line on stderr that names the field, no traceback, nothing written.
"""

import pytest

from underact.cli import main

GOOD = 'kind = "finite-time"\nname = "x"\nbeta = [3.0, 12.0, 48.0, 192.0]\ngamma = 1e-4\n'

CASES = [
    ("unknown key", GOOD + "foo = 1\n", "unknown field 'foo'"),
    ("misspelt gamma", GOOD.replace("gamma", "gama"), "missing field 'gamma'"),
    ("missing name", GOOD.replace('name = "x"\n', ""), "missing field 'name'"),
    ("missing beta", GOOD.replace("beta = [3.0, 12.0, 48.0, 192.0]\n", ""),
     "missing field 'beta'"),
    ("beta a number", GOOD.replace("[3.0, 12.0, 48.0, 192.0]", "3.0"), "beta"),
    ("beta negative", GOOD.replace("[3.0,", "[-3.0,"), "beta"),
    ("gamma a string", GOOD.replace("1e-4", '"fast"'), "gamma"),
    ("tau out of range", GOOD + "tau = 0.5\n", "tau"),
    ("a_factor zero", GOOD + "a_factor = 0.0\n", "a_factor"),
    ("a_estimator negative", GOOD + "a_estimator = -1.0\n", "a_estimator"),
    ("rbf unknown key", GOOD + "[controller.rbf]\nsigma = 1.0\ninput_scale = [1, 10, 1, 10]\n"
     "levels = [-1.0, 0.0, 1.0]\nwidth = 2\n", "unknown field 'width'"),
    ("rbf missing sigma", GOOD + "[controller.rbf]\ninput_scale = [1, 10, 1, 10]\n"
     "levels = [-1.0, 0.0, 1.0]\n", "missing field 'sigma'"),
    ("sliding mode missing k", 'kind = "sliding-mode"\nsurface_poles = [-4.6, -11.4, -51.0]\n'
     'eta = 50.0\nphi = 0.1\n', "missing field 'k'"),
    ("sliding mode unknown key", 'kind = "sliding-mode"\nsurface_poles = [-4.6, -11.4, -51.0]\n'
     'k = 125.0\neta = 50.0\nphi = 0.1\nspeed = 2\n', "unknown field 'speed'"),
    ("lqr unknown key", 'kind = "lqr"\nweights = 1\n', "unknown field 'weights'"),
    ("unknown kind", 'kind = "pid"\n', "pid"),
]


@pytest.mark.parametrize("label,body,message", CASES, ids=[c[0] for c in CASES])
def test_bad_controller_file(tmp_path, capsys, label, body, message):
    f = tmp_path / "c.toml"
    f.write_text("[controller]\n" + body)
    out = tmp_path / "out"
    rc = main(["run", "near-upright", "--controller", str(f), "--t-final", "0.01",
               "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert message in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_good_file_runs(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[controller]\n" + GOOD)
    assert main(["run", "near-upright", "--controller", str(f), "--t-final", "0.01",
                 "--out", str(tmp_path / "out")]) == 0
