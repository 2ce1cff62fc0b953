import numpy as np
import pytest

from underact.networks import RBFNetwork


def test_grid_default_size():
    net = RBFNetwork.grid(4)
    assert net.n_nodes == 81 and net.n_weights == 82
    assert net.input_scale == (1.0, 10.0, 1.0, 10.0)


def test_exact_at_a_center():
    net = RBFNetwork.grid(4)
    c = net.centers_array()[17]
    z = c * np.asarray(net.input_scale)
    f = net.features(z)
    assert f[17] == 1.0 and f[-1] == 1.0
    assert np.all(f[:-1] <= 1.0)
    # a neighbour one grid step away along one axis: exp(-1/sigma^2)
    j = next(i for i, cc in enumerate(net.centers_array()) if np.sum(np.abs(cc - c)) == 1.0)
    assert f[j] == pytest.approx(np.exp(-1.0))


def test_batch_shape():
    net = RBFNetwork.grid(2, levels=(-1, 1), sigma=0.5, input_scale=(1, 1))
    assert net.features(np.zeros((3, 5, 2))).shape == (3, 5, 5)


def test_validation():
    with pytest.raises(ValueError, match="sigma"):
        RBFNetwork.grid(4, sigma=0.0)
    with pytest.raises(ValueError, match="input_scale"):
        RBFNetwork.grid(2, input_scale=(1.0, -1.0))
    with pytest.raises(ValueError, match="centers"):
        RBFNetwork(centers=((0.0, 0.0, 0.0),), input_scale=(1.0, 1.0))
