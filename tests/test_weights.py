"""Cardinal weights: δ_ij at the examples, partition of unity, linear precision, continuity, degenerate input."""

from __future__ import annotations

import numpy as np
import pytest

from engine.weights import CardinalWeights, WeightsError, cubic_bspline


def scattered(n=30, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(size=(n, 4)) * [1.2, 0.3, 0.2, 60.0] + [0.2, -0.1, -0.1, -30.0]


def test_cardinal_at_examples_and_sum_to_one():
    p = scattered()
    w = CardinalWeights.fit(p)
    np.testing.assert_allclose(w(p), np.eye(len(p)), atol=1e-9)
    probe = scattered(500, seed=5)
    np.testing.assert_allclose(w(probe).sum(axis=-1), 1.0, atol=1e-9)


def test_linear_functions_are_reproduced():
    p = scattered()
    w = CardinalWeights.fit(p)
    f = p @ np.array([0.5, -2.0, 3.0, 0.01]) + 0.7
    probe = scattered(200, seed=9)
    np.testing.assert_allclose(w(probe) @ f, probe @ np.array([0.5, -2.0, 3.0, 0.01]) + 0.7, atol=1e-9)


def test_continuity_and_locality():
    p = scattered()
    w = CardinalWeights.fit(p)
    x = p[3] + np.linspace(0, 1, 2001)[:, None] * (p[7] - p[3])
    jumps = np.abs(np.diff(w(x), axis=0)).max()
    assert jumps < 0.02  # a 2000-step path sees no jump
    # the B-spline is C2 and has compact support
    u = np.linspace(0, 1.2, 1201)
    b = cubic_bspline(u)
    assert b[0] == 1.0 and np.all(b[u >= 1.0] == 0.0) and np.abs(np.diff(b, 2)).max() < 1e-4


def test_each_rbf_reaches_twice_its_nearest_neighbour_and_no_further():
    # SEED: R_i is centred at p_i with a radius twice the distance to the nearest other example (scaled units)
    p = scattered()
    w = CardinalWeights.fit(p)
    s = w.scale_points(p)
    dist = np.linalg.norm(s[:, None] - s[None], axis=-1)
    np.fill_diagonal(dist, np.inf)
    np.testing.assert_allclose(w.radii, 2.0 * dist.min(axis=1), rtol=1e-12)
    probe = scattered(500, seed=5)
    lin, rbf = w.basis(probe)
    reach = np.linalg.norm(w.scale_points(probe)[:, None] - s[None], axis=-1) / w.radii
    assert np.all(rbf[reach >= 1.0] == 0.0) and np.all(rbf[reach < 0.99] > 0.0)
    assert 0.05 < (reach < 1.0).mean() < 0.9  # each probe sees some of the RBFs, not all
    # beyond every support the weights are the least-squares hyperplane alone
    far = p.mean(axis=0) + 5.0 * (p.max(axis=0) - p.min(axis=0))
    np.testing.assert_allclose(w(far), w.basis(far)[0] @ w.a, atol=1e-12)
    # pseudo-examples (points past the examples) leave the examples' own radii alone
    refit = CardinalWeights.fit(np.concatenate([p, probe[:5]]), np.concatenate([np.eye(30), w(probe[:5])]), example_count=30,
                                linear_from=w)
    np.testing.assert_allclose(refit.radii[:30], w.radii, rtol=1e-12)


def test_scaling_makes_units_irrelevant():
    p = scattered()
    probe = scattered(50, seed=3)
    degrees = CardinalWeights.fit(p)(probe)
    radians = p.copy(); radians[:, 3] = np.radians(p[:, 3])
    pr = probe.copy(); pr[:, 3] = np.radians(probe[:, 3])
    np.testing.assert_allclose(CardinalWeights.fit(radians)(pr), degrees, atol=1e-9)


def test_constant_parameter_is_dropped():
    p = scattered(12)
    p[:, 2] = 0.05
    w = CardinalWeights.fit(p)
    assert list(w.kept) == [True, True, False, True]
    moved = p.copy(); moved[:, 2] = 9.0  # its value no longer matters
    np.testing.assert_allclose(w(moved), np.eye(12), atol=1e-9)


def test_degenerate_inputs_have_clear_errors():
    p = scattered(8)
    p[5] = p[2]
    with pytest.raises(WeightsError, match="c and f have the same parameters"):
        CardinalWeights.fit(p, names=list("abcdefgh"))
    with pytest.raises(WeightsError, match="3 examples cannot span 4 varying parameters"):
        CardinalWeights.fit(scattered(3))
    line = np.linspace(0, 1, 6)[:, None] * [[1.0, 2.0]]
    with pytest.raises(WeightsError, match="lower-dimensional"):
        CardinalWeights.fit(line)
    one = CardinalWeights.fit(np.array([[0.3, 4.0]]))
    np.testing.assert_allclose(one(np.array([[0.0, 0.0], [1.0, 1.0]])), 1.0)


def test_pseudo_examples_carry_their_target_weights():
    p = scattered(20)
    base = CardinalWeights.fit(p)
    extra = scattered(3, seed=11)
    target = base(extra) + np.array([0.2, -0.2] + [0.0] * 18)  # rows still sum to 1
    w = CardinalWeights.fit(np.vstack([p, extra]), np.vstack([np.eye(20), target]), example_count=20)
    np.testing.assert_allclose(w(p), np.eye(20), atol=1e-9)
    np.testing.assert_allclose(w(extra), target, atol=1e-9)
    np.testing.assert_allclose(w(scattered(100, seed=4)).sum(-1), 1.0, atol=1e-9)
    again = CardinalWeights.from_arrays(w.to_arrays("x/"), "x/")
    assert np.array_equal(again(extra), w(extra))
