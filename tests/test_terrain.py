"""Heightfield terrain: bilinear sampling, clamping at the edges, validation naming the field."""

import numpy as np
import pytest

from engine.terrain import Terrain, TerrainError


def spec(heights, origin=(1.0, -2.0), cell=0.5):
    return {"heightfield": {"origin": list(origin), "cell_m": cell, "heights": heights}}


def test_samples_are_hit_exactly_at_their_grid_points():
    rng = np.random.default_rng(0)
    grid = rng.normal(size=(4, 6))
    t = Terrain.from_spec(spec(grid.tolist()))
    k, i = np.meshgrid(np.arange(4), np.arange(6), indexing="ij")
    np.testing.assert_allclose(t.height(1.0 + i * 0.5, -2.0 + k * 0.5), grid, atol=1e-12)


def test_bilinear_reproduces_a_plane_and_a_saddle():
    x = 1.0 + 0.5 * np.arange(5)
    z = -2.0 + 0.5 * np.arange(3)
    plane = 0.3 * x[None, :] - 0.7 * z[:, None] + 0.1
    t = Terrain.from_spec(spec(plane.tolist()))
    rng = np.random.default_rng(1)
    px, pz = rng.uniform(1.0, 3.0, 50), rng.uniform(-2.0, -1.0, 50)
    np.testing.assert_allclose(t.height(px, pz), 0.3 * px - 0.7 * pz + 0.1, atol=1e-12)
    # One cell with corners 0,1 / 1,0: centre is the mean, 0.5.
    saddle = Terrain([0.0, 0.0], 1.0, [[0.0, 1.0], [1.0, 0.0]])
    assert saddle.height(0.5, 0.5) == pytest.approx(0.5)
    assert saddle.height(0.25, 0.0) == pytest.approx(0.25)


def test_outside_the_grid_takes_the_nearest_edge_value():
    t = Terrain([0.0, 0.0], 1.0, [[0.0, 2.0], [4.0, 6.0]])
    assert t.height(-5.0, -5.0) == pytest.approx(0.0)
    assert t.height(9.0, 9.0) == pytest.approx(6.0)
    assert t.height(0.5, 30.0) == pytest.approx(5.0)
    assert t.height(-1.0, 0.5) == pytest.approx(2.0)


def test_single_sample_and_single_row_fields_are_constant_or_one_dimensional():
    assert Terrain.flat(0.25).height(np.array([[3.0, -7.0]]), 1.0) == pytest.approx(0.25)
    row = Terrain([0.0, 0.0], 1.0, [[0.0, 1.0, 3.0]])
    np.testing.assert_allclose(row.height([0.5, 1.5, 5.0], [-1.0, 9.0, 0.0]), [0.5, 2.0, 3.0])


def test_height_at_points_and_round_trip_through_spec():
    t = Terrain.from_spec(spec([[0.0, 1.0], [2.0, 3.0]], origin=(0, 0), cell=1.0))
    pts = np.array([[0.5, 99.0, 0.5], [1.0, 0.0, 1.0]])
    np.testing.assert_allclose(t.height_at(pts), [1.5, 3.0])
    again = Terrain.from_spec(t.to_spec())
    np.testing.assert_array_equal(again.heights, t.heights)
    # the inner heightfield object alone is accepted too, a Terrain passes through, None stays None
    assert Terrain.from_spec(t.to_spec()["heightfield"]).cell_m == 1.0
    assert Terrain.from_spec(t) is t and Terrain.from_spec(None) is None


@pytest.mark.parametrize(
    "bad, field",
    [
        ({"heightfield": {"cell_m": 1, "heights": [[0]]}}, "heightfield.origin"),
        (spec([[0.0]], origin=(0.0,)), "heightfield.origin"),
        (spec([[0.0]], origin=(0.0, float("nan"))), "heightfield.origin[1]"),
        (spec([[0.0]], cell=0.0), "heightfield.cell_m"),
        (spec([[0.0]], cell=5e-324), "heightfield.cell_m"),  # positive, but half of it is 0
        (spec([[0.0]], cell=9e-5), "heightfield.cell_m"),
        (spec([[0.0]], cell="1"), "heightfield.cell_m"),
        (spec([]), "heightfield.heights"),
        (spec([[0.0, 1.0], [2.0]]), "heightfield.heights[1]"),
        (spec([[0.0, 1.0], [2.0, float("inf")]]), "heightfield.heights[1][1]"),
        (spec([[0.0, "x"]]), "heightfield.heights[0][1]"),
        (spec([[0.0], 5]), "heightfield.heights[1]"),
        (spec([[0.0, 1.0], [1e308, 0.0]]), "heightfield.heights[1][0]"),  # finite, but overflows a walk
        (spec([[0.0]], cell=1e300), "heightfield"),
        ("flat", "heightfield"),
    ],
)
def test_invalid_terrain_names_the_field(bad, field):
    with pytest.raises(TerrainError) as err:
        Terrain.from_spec(bad)
    assert err.value.field == field
    assert field in str(err.value)


def test_support_is_the_plane_under_the_sole_and_level_across_edges():
    from engine.terrain import MAX_SUPPORT_SLOPE

    xs, zs = np.arange(0.0, 4.01, 0.05), np.arange(0.0, 4.01, 0.05)
    ramp = Terrain([0.0, 0.0], 0.05, 0.06 * xs[None, :] - 0.03 * zs[:, None])  # y = 0.06 x - 0.03 z
    for yaw in np.radians([0.0, 30.0, 90.0, -135.0]):
        slope, above = ramp.support(2.0, 2.0, yaw)
        np.testing.assert_allclose(slope, [0.06, -0.03], atol=1e-12)
        assert above == pytest.approx(0.0, abs=1e-12)
    # a step's edge under the sole: no plane, the foot stays level
    step = Terrain([0.0, 0.0], 0.01, np.where(np.arange(0.0, 2.0, 0.01) >= 1.0, 0.17, 0.0)[:, None].repeat(3, axis=1))
    assert np.all(step.support(0.01, 0.95, 0.0)[0] == 0.0)
    assert np.all(step.support(0.01, 0.5, 0.0)[0] == 0.0)  # on the flat tread
    # too steep to stand flat-footed on: capped
    steep = Terrain([0.0, 0.0], 0.05, 0.9 * zs[:, None].repeat(3, axis=1))
    assert np.hypot(*steep.support(0.05, 2.0, 0.0)[0]) == pytest.approx(MAX_SUPPORT_SLOPE)


def test_a_slope_starting_under_the_sole_holds_the_foot_from_heel_to_toe():
    # Level, then rising 20 % from z = 1 (under the ankle): the foot stood level with its toes 34 mm into the
    # slope. It rests on the heel and the toe (their line: 0.034 m over the 0.22 m between them) and the
    # footprint's height the terrain fills in is where that line passes over the ankle's ground point.
    zs = np.arange(0.0, 2.01, 0.01)
    foot_of_slope = Terrain([0.0, 0.0], 0.01, (0.2 * np.maximum(zs - 1.0, 0.0))[:, None].repeat(3, axis=1))
    slope, above = foot_of_slope.support(0.01, 1.0, 0.0)
    np.testing.assert_allclose(slope, [0.0, 0.034 / 0.22], atol=1e-9)
    assert above == pytest.approx(0.05 * 0.034 / 0.22)
    # a riser ahead of the toes (a hollow 8.5 cm deep under the heel-toe line) is no slope's foot: level
    riser = Terrain([0.0, 0.0], 0.01, np.where(zs >= 1.0, 0.17, 0.0)[:, None].repeat(3, axis=1))
    slope, above = riser.support(0.01, 0.88, 0.0)
    assert np.all(slope == 0.0) and above == 0.0
    # a valley (30 % slopes meeting under the sole, a hollow 3.3 cm deep under the heel-toe line) is ground, not
    # a riser's edge: the sole spans it from heel to toe (it stood level, its toes 22 mm into the far slope)
    valley = Terrain([0.0, 0.0], 0.01, (0.3 * np.abs(zs - 1.0))[:, None].repeat(3, axis=1))
    slope, above = valley.support(0.01, 0.94, 0.0)
    np.testing.assert_allclose(slope, [0.0, 0.0], atol=1e-9)  # heel and toe at one height: level, but raised
    assert above == pytest.approx(0.3 * 0.11 - 0.3 * 0.06)
    slope, above = valley.support(0.01, 0.90, 0.0)  # heel farther up the near side: tilted onto the line
    np.testing.assert_allclose(slope, [0.0, 0.3 * (0.07 - 0.15) / 0.22], atol=1e-9)
