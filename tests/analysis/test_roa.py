"""Region-of-attraction maps over a grid of initial states."""

import json

import numpy as np
import pytest

from underact.analysis.roa import parse_axis, roa_map
from underact.cli import main
from underact.errors import ConfigError


def test_parse_axis():
    a = parse_axis("phi:-1:1:5")
    np.testing.assert_allclose(a.values, [-1, -0.5, 0, 0.5, 1])
    for bad in ("phi:-1:1", "phi:1:-1:5", "phi:-1:1:1", "phi:a:1:5", "phi:-1:inf:5"):
        with pytest.raises(ConfigError, match="--grid"):
            parse_axis(bad)


def test_map_of_a_small_grid():
    """phi(0) at -1.7, 0, 1.7 and phi_dot(0) at -1, 0, 1: the starts past pi/2 are outside
    the normal form (not settled, marked); the upright starts settle."""
    (m,) = roa_map("qube-servo-2", ["tuned"], "near-upright", parse_axis("phi:-1.7:1.7:3"),
                   parse_axis("phi_dot:-1:1:3"), t_final=3.0)
    assert m.settled.shape == (3, 3)
    assert np.all(m.outside[:, [0, 2]]) and not np.any(m.outside[:, 1])
    assert not np.any(m.settled[:, [0, 2]])
    assert np.all(m.settled[:, 1])
    assert m.settled_fraction == pytest.approx(3 / 9)
    d = m.to_dict()
    assert d["settled_fraction"] == pytest.approx(1 / 3) and d["x"]["name"] == "phi"
    with pytest.raises(ConfigError, match="not a state"):
        roa_map("qube-servo-2", ["tuned"], "near-upright", parse_axis("alpha:-1:1:3"),
                parse_axis("phi_dot:-1:1:3"))
    with pytest.raises(ConfigError, match="different"):
        roa_map("qube-servo-2", ["tuned"], "near-upright", parse_axis("phi:-1:1:3"),
                parse_axis("phi:-1:1:3"))


def test_cli_roa(tmp_path, capsys):
    out = tmp_path / "roa"
    assert main(["roa", "near-upright", "--grid", "phi:-0.4:0.4:3", "theta:-0.5:0.5:3",
                 "--controller", "lqr", "--t-final", "3", "--out", str(out)]) == 0
    assert "lqr:" in capsys.readouterr().out
    doc = json.loads((out / "roa.json").read_text())
    assert len(doc["maps"]) == 1 and len(doc["maps"][0]["settled"]) == 3
    assert (out / "roa.png").stat().st_size > 10_000
    bad = tmp_path / "bad"
    assert main(["roa", "near-upright", "--grid", "phi:0:1:1", "phi_dot:0:1:3",
                 "--out", str(bad)]) == 2
    assert not bad.exists()
