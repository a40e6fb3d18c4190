"""Generic time g_M and its inverse: definition, inverse property, batching, validation."""

from __future__ import annotations

import numpy as np
import pytest

from engine.timewarp import KeytimeError, generic_grid, generic_time, generic_time_inverse, stack_keytimes, validate_keytimes


def test_generic_time_matches_the_definition():
    k = np.array([0.0, 0.2, 0.5, 0.9])
    t = np.array([0.0, 0.1, 0.2, 0.35, 0.5, 0.7, 0.9])
    np.testing.assert_allclose(generic_time(t, k), [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
    np.testing.assert_allclose(generic_time_inverse([0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0], k), t)


def test_inverse_round_trip_batched():
    rng = np.random.default_rng(1)
    k = np.cumsum(rng.uniform(0.05, 0.5, size=(6, 5)), axis=-1)  # 6 examples, 5 keytimes
    g = rng.uniform(0.0, 4.0, size=(6, 40))
    t = generic_time_inverse(g, k)
    assert t.shape == (6, 40)
    np.testing.assert_allclose(generic_time(t, k), g, atol=1e-12)
    # one set of generic times against many keytime rows broadcasts to (n, T)
    shared = generic_time_inverse(np.linspace(0, 4, 9), k)
    assert shared.shape == (6, 9)
    np.testing.assert_allclose(shared[:, ::2], k, atol=1e-12)


def test_outside_the_keytimes_extrapolates_the_end_segments():
    k = np.array([1.0, 2.0, 4.0])
    np.testing.assert_allclose(generic_time([0.0, 6.0], k), [-1.0, 3.0])
    np.testing.assert_allclose(generic_time_inverse([-1.0, 3.0], k), [0.0, 6.0])


def test_grid_holds_the_keytimes():
    g = generic_grid(4, 8)
    assert g.size == 25 and g[0] == 0.0 and g[-1] == 3.0 and g[8] == 1.0


@pytest.mark.parametrize(
    "bad, match",
    [([0.0], "at least 2"), ([0.0, 0.3, 0.3], "strictly increasing"), ([0.0, np.nan], "finite"),
     ([0.5, 0.2], "K0=0.5 >= K1=0.2")],
)
def test_validation_errors(bad, match):
    with pytest.raises(KeytimeError, match=match):
        validate_keytimes(bad)


def test_library_keytimes_need_one_count():
    with pytest.raises(KeytimeError, match="same number of keytimes: a has 3, b has 4"):
        stack_keytimes([[0, 1, 2], [0, 1, 2, 3]], ["a", "b"])
    with pytest.raises(KeytimeError, match="outside the clip"):
        validate_keytimes([0.0, 2.0], duration=1.0)
    assert stack_keytimes([[0, 1], [0, 2]]).shape == (2, 2)


def test_grid_with_counts_per_interval():
    g = generic_grid(4, [2, 4, 1])
    np.testing.assert_allclose(g, [0, 0.5, 1, 1.25, 1.5, 1.75, 2, 3])
