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


def test_region_over_sampled_plants():
    """The grid on 4 plants within +-20 %: each point's fraction of plants is one of
    0, 1/4, ..., 1 and equals a direct simulation of that start on those plants; the mean
    over the grid of the per-point fractions equals the mean of the per-plant fractions."""
    import underact as ua
    from underact.analysis.roa import roa_over_plants
    from underact.controllers.files import make_controller
    from underact.registry import draw_factors, plant_for

    xa, ya = parse_axis("phi:-1.2:1.2:3"), parse_axis("phi_dot:-6:6:3")
    (s,) = roa_over_plants("qube-servo-2", ["lqr"], "near-upright", xa, ya, n_plants=4,
                           uncertainty=0.2, seed=2, t_final=3.0)
    assert s.fraction.shape == (3, 3) and s.per_plant.shape == (4,)
    assert np.all(np.isin(4 * s.fraction, [0, 1, 2, 3, 4]))
    assert s.fraction.mean() == pytest.approx(s.per_plant.mean())
    assert 0 < s.fraction.mean() < 1  # the corners are hard, the centre is not
    nom = ua.plant_params("qube-servo-2")
    fields = tuple(plant_for(nom).uncertain_fields)
    f = draw_factors(fields, range(4), level=0.2, seed=2, n_total=4)
    plants = [nom.perturbed(**dict(zip(fields, r.tolist(), strict=True))) for r in f]
    x0 = np.array([0.0, 0.0, 1.2, -6.0])  # the (phi = 1.2, phi_dot = -6) corner
    t = ua.simulate(plants, make_controller("lqr", "qube-servo-2", nom), np.tile(x0, (4, 1)),
                    t_final=3.0, stop_on_settle=True)
    assert s.fraction[0, 2] == np.mean(np.asarray(t["settled"], bool))
    assert s.to_dict()["plants"] == 4
    with pytest.raises(ConfigError, match="--plants"):
        roa_over_plants("qube-servo-2", ["lqr"], "near-upright", xa, ya, n_plants=0,
                        uncertainty=0.2)
