"""The separable RBF evaluation equals the direct Gaussian formula."""

import numpy as np

from controller.rbf import GridRbf


def test_separable_equals_direct_formula():
    rng = np.random.default_rng(1)
    net = GridRbf([-1.5, -6.0, -150.0], [1.5, 6.0, 150.0], n_centres=9)
    assert net.n_nodes == 729
    for _ in range(10):
        x = rng.normal(size=(3, 3)) * [[1.0, 4.0, 100.0]]
        np.testing.assert_allclose(net.regressors(x), net.regressors_direct(x), rtol=1e-13)


def test_single_node_value_by_hand():
    net = GridRbf([0.0, 0.0], [1.0, 2.0], n_centres=2, n_joints=1, width_factor=0.5)
    # centres: input 0 in {0, 1} (width 0.5), input 1 in {0, 2} (width 1.0)
    xi = net.regressors(np.array([[0.2, 1.5]]))
    # node index a0 + 2 a1; node 3 = centre (1, 2)
    expected = np.exp(-((0.2 - 1.0) ** 2) / (2 * 0.25) - (1.5 - 2.0) ** 2 / (2 * 1.0))
    assert xi[0, 3] == np.float64(expected) or abs(xi[0, 3] - expected) < 1e-15
    assert xi.shape == (1, 4)


def test_widths_follow_spacing():
    net = GridRbf([-1.0], [1.0], n_centres=5, n_joints=2)
    np.testing.assert_allclose(net.widths, 0.5)
