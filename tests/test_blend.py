"""Generic-time blending: corresponding poses, weighted keytimes, analytic rotation sums, fast vs exact bound."""

from __future__ import annotations

import numpy as np
import pytest

from engine import quat
from engine.blend import FastBlender, GenericGrid, align_examples, blend_exact, exact_step
from engine.motion import Motion
from engine.skeleton import Skeleton
from engine.timewarp import generic_time
from engine.weights import CardinalWeights
from interp_toys import swing_example

Y = np.array([0.0, 1.0, 0.0])
# The fast path's stated bound against the exact path (at most 1e-3 rad and 1 mm).
FAST_BOUND_RAD = 1e-3
FAST_BOUND_M = 1e-3


def ramp_motion(keytimes, height: float, fps: float = 100.0) -> Motion:
    """Root x = generic time; root y = height; one joint yaw = 0.3·generic time (a known function of g)."""
    k = np.asarray(keytimes, dtype=float)
    t = np.arange(int(round(k[-1] * fps)) + 1) / fps
    g = generic_time(t, k)
    sk = Skeleton(("Root", "Tip"), [-1, 0], [[0, 0, 0], [0, 1, 0]])
    rot = quat.identity((t.size, 2))
    rot[:, 1] = quat.from_axis_angle(Y, 0.3 * g)
    return Motion(sk, fps, np.stack([g, np.full_like(g, height), np.zeros_like(g)], -1), rot)


def test_two_examples_blend_corresponding_poses_not_same_clock():
    ka, kb = np.array([0.0, 0.2, 1.0]), np.array([0.0, 0.6, 1.4])
    a, b = ramp_motion(ka, 1.0), ramp_motion(kb, 3.0)
    w = np.array([0.25, 0.75])
    step = exact_step(a.skeleton, [a, b], np.stack([ka, kb]), w)
    np.testing.assert_allclose(step.keytimes, 0.25 * ka + 0.75 * kb)
    t = np.linspace(0.0, step.keytimes[-1], 57)
    root, rot = step.sample(t)
    g = generic_time(t, step.keytimes)
    # both examples are at generic time g, so x = g and y = the weighted heights
    np.testing.assert_allclose(root[:, 0], g, atol=1e-12)
    np.testing.assert_allclose(root[:, 1], 0.25 * 1.0 + 0.75 * 3.0, atol=1e-12)
    np.testing.assert_allclose(quat.angle_between(rot[:, 1], quat.from_axis_angle(Y, 0.3 * g)), 0.0, atol=1e-7)
    # a same-clock blend would differ: example a is at generic time g_a(t) != g_b(t)
    same_clock = 0.25 * generic_time(t, ka) + 0.75 * generic_time(np.minimum(t, kb[-1]), kb)
    assert np.abs(same_clock - g).max() > 0.05


def test_rotation_sum_matches_the_analytic_normalised_sum_and_negative_weights():
    thetas = np.array([0.1, 0.7, -0.4])
    sk = Skeleton(("Root", "Tip"), [-1, 0], [[0, 0, 0], [0, 1, 0]])
    motions = []
    for sign, th in zip((1.0, -1.0, -1.0), thetas):
        rot = quat.identity((11, 2))
        rot[:, 1] = sign * quat.from_axis_angle(Y, np.full(11, th))  # some examples' signs flipped: it must not matter
        motions.append(Motion(sk, 10, np.zeros((11, 3)), rot))
    k = np.tile([0.0, 0.5, 1.0], (3, 1))
    for w in (np.array([0.2, 0.5, 0.3]), np.array([1.4, -0.6, 0.2])):
        _, rot = blend_exact(motions, k, w, np.array([0.3]))
        expect = 2 * np.arctan2(w @ np.sin(thetas / 2), w @ np.cos(thetas / 2))
        np.testing.assert_allclose(quat.angle_between(rot[0, 1], quat.from_axis_angle(Y, expect)), 0.0, atol=1e-7)


def test_hemisphere_alignment_rule():
    q = quat.from_axis_angle(np.tile(Y, (4, 1)), np.array([0.0, 0.5, 1.0, 1.5]))
    q[[1, 3]] *= -1
    al = align_examples(q)
    assert np.all(al @ al[0] > 0)
    # the reference is the examples' common one, not example 0: here the last example lies in the other
    # hemisphere of the sum aligned to example 0 alone, and is flipped into the sum's
    q = quat.normalize(np.array([[-0.284, 0.67, -0.191, -0.659], [-0.073, 0.25, -0.956, -0.138],
                                 [-0.107, -0.396, 0.721, -0.558], [-0.431, 0.045, 0.862, -0.262]]))
    to_first = quat.align_hemisphere(q, q[0])
    reference = quat.normalize(to_first.sum(axis=0))
    assert to_first[3] @ reference < 0.0
    al = align_examples(q)
    assert np.all(al @ reference > 0.0)
    np.testing.assert_allclose(np.abs(al), np.abs(q))  # each example only flipped, if at all


def swing_library(n=12, joints=6):
    rng = np.random.default_rng(2)
    params = rng.uniform([0.5, -1.0], [1.5, 1.0], size=(n, 2))
    ex = [
        swing_example(p, duration=0.5 + 0.3 * rng.uniform(), keytimes_frac=[0, 0.15 + 0.1 * rng.uniform(), 0.55, 1.0],
                      joints=joints, name=f"s{i}")
        for i, p in enumerate(params)
    ]
    return params, ex


def test_fast_path_stays_within_the_stated_bound_of_the_exact_path():
    params, ex = swing_library()
    motions = [e.motion for e in ex]
    keys = np.stack([e.keytimes for e in ex])
    weights = CardinalWeights.fit(params)
    grid = GenericGrid(motions, keys)  # automatic density
    fast = FastBlender(grid, weights)
    worst_rad = worst_m = 0.0
    for p in np.random.default_rng(3).uniform([0.4, -1.1], [1.6, 1.1], size=(10, 2)):  # includes extrapolation
        w = weights(p)
        exact = exact_step(motions[0].skeleton, motions, keys, w)
        quick = fast.step(p)
        np.testing.assert_allclose(quick.keytimes, exact.keytimes, atol=1e-12)
        t = np.linspace(exact.keytimes[0], exact.keytimes[-1], 301)
        re, qe = exact.sample(t)
        rf, qf = quick.sample(t)
        worst_rad = max(worst_rad, quat.angle_between(qe, qf).max())
        worst_m = max(worst_m, np.linalg.norm(re - rf, axis=-1).max())
        # the blended grid equals the plain weighted sum of the examples' grid poses
        keys_f, roots_f, rots_f = fast.grid_poses(p)
        plain = np.einsum("l,slc->sc", w, grid.example_poses(np.arange(grid.sample_count)))
        np.testing.assert_allclose(keys_f, w @ keys, atol=1e-12)
        np.testing.assert_allclose(roots_f, plain[:, :3], atol=1e-5)
        np.testing.assert_allclose(rots_f.reshape(len(plain), -1), plain[:, 3:], atol=1e-5)
    assert worst_rad <= FAST_BOUND_RAD and worst_m <= FAST_BOUND_M, (worst_rad, worst_m)


def test_to_motion_covers_the_keytimes():
    _, ex = swing_library(n=4)
    keys = np.stack([e.keytimes for e in ex])
    # a duration just past a whole frame count (rounded, it would end short of the heel strike) and one just short
    for w in (np.array([0.152, 0.452, 0.187, 0.209]), np.full(4, 0.25)):
        step = exact_step(ex[0].motion.skeleton, [e.motion for e in ex], keys, w)
        m = step.to_motion(60)
        frames = step.duration * 60
        assert m.frame_count == int(np.ceil(frames)) + 1, frames
        root, _ = step.sample([step.keytimes[0], step.keytimes[-1]])
        np.testing.assert_allclose(m.root_positions[[0, -1]], root, atol=1e-9)
        np.testing.assert_allclose(np.diff(step.frame_times(60))[:-1], 1 / 60)  # on the frame clock but the last


def test_adaptive_grid_is_denser_where_the_motion_bends():
    from engine.blend import adaptive_generic_grid

    _, ex = swing_library(n=3)
    keys = np.stack([e.keytimes for e in ex])
    counts = np.array([20, 20, 20])
    g = adaptive_generic_grid([e.motion for e in ex], keys, counts)
    assert g.size == 61 and np.all(np.diff(g) > 0)
    np.testing.assert_allclose(g[[0, 20, 40, 60]], [0, 1, 2, 3])  # keytimes stay on the grid
    spacing = np.diff(g)
    assert spacing.max() > 1.5 * spacing.min()  # not uniform: it follows the bend


def test_clip_bank_samples_like_motion_sample():
    from engine.blend import ClipBank

    _, ex = swing_library(n=3)
    motions = [e.motion for e in ex]
    times = np.random.default_rng(8).uniform(-0.1, 1.0, size=(3, 17))
    roots, rots = ClipBank(motions).sample(times)
    for m, t, r, q in zip(motions, times, roots, rots):
        er, eq, _ = m.sample(t)
        np.testing.assert_array_equal(r, er)
        np.testing.assert_array_equal(q, eq)


def test_grid_lerp_takes_the_shorter_arc_where_blended_sums_point_apart():
    """Blended sums of neighbouring grid samples can point apart (q and nearly -q: the same rotation), e.g.
    where extrapolating weights nearly cancel. The sampler must lerp along the shorter arc, not through the
    near-zero midpoint. Here every other grid sample of the one example stores its rotation negated."""
    from engine.timewarp import generic_grid

    sk = Skeleton(("Root", "Tip"), [-1, 0], [[0, 0, 0], [0, 1, 0]])
    keys = np.array([[0.0, 0.5, 1.0]])
    generic = generic_grid(3, 8)
    angle = np.radians(40.0) + 0.1 * generic  # the tip turns slowly about X
    tip = quat.from_axis_angle(np.array([1.0, 0.0, 0.0]), angle)
    tip[1::2] *= -1.0
    poses = np.zeros((generic.size, 1, 11))
    poses[:, 0, 6] = 1.0  # the root joint: identity
    poses[:, 0, 7:] = tip
    arrays = {"samples_per_interval": np.array([8, 8]), "generic": generic, "varying": np.arange(11),
              "constant": np.arange(0), "poses": poses.astype(np.float32), "common": np.zeros((generic.size, 0))}
    motion = Motion(sk, 100.0, np.zeros((2, 3)), quat.identity((2, 2)))
    grid = GenericGrid.from_arrays([motion], keys, arrays)
    times = 0.25 * (generic[:-1] + generic[1:])  # midway between neighbouring samples (generic g = 2t here)
    _, rot = grid.blend_steps(np.array([[1.0]])).sample(np.zeros(times.size, int), times)
    expected = quat.from_axis_angle(np.array([1.0, 0.0, 0.0]), np.radians(40.0) + 0.1 * 2.0 * times)
    np.testing.assert_allclose(quat.angle_between(rot[:, 1], expected), 0.0, atol=1e-3)
    np.testing.assert_allclose(quat.angle_between(rot[:, 0], quat.identity()), 0.0, atol=1e-6)


def test_separately_made_steps_mix_toward_another_at_the_same_generic_time():
    from engine.blend import StepBlends
    from engine.timewarp import generic_time_inverse

    ka, kb = np.array([0.0, 0.2, 1.0]), np.array([0.0, 0.6, 1.4])
    a, b = ramp_motion(ka, 1.0), ramp_motion(kb, 3.0)
    steps = StepBlends.of([exact_step(a.skeleton, [a, b], np.stack([ka, kb]), w) for w in ([1.0, 0.0], [0.0, 1.0])])
    t = np.linspace(0.0, 1.0, 11)
    share = np.linspace(0.0, 1.0, 11)
    root, rot = steps.sample(np.zeros(11, int), t, np.ones(11, int), share)
    g = generic_time(t, ka)
    # both ramps are at generic time g (x = g), the heights mixed by the share, the yaw 0.3·g throughout
    np.testing.assert_allclose(root[:, 0], g, atol=1e-9)
    np.testing.assert_allclose(root[:, 1], 1.0 + 2.0 * share, atol=1e-9)
    np.testing.assert_allclose(quat.angle_between(rot[:, 1], quat.from_axis_angle(Y, 0.3 * g)), 0.0, atol=1e-6)
    r1, _ = steps.sample(np.ones(1, int), generic_time_inverse(g[-1:], kb))
    np.testing.assert_allclose(root[-1], r1[0], atol=1e-9)


def test_a_grid_past_its_memory_bound_is_refused_before_it_is_made(monkeypatch):
    import engine.blend as blend_module

    _, ex = swing_library(n=4)
    motions, keys = [e.motion for e in ex], np.stack([e.keytimes for e in ex])
    needed = GenericGrid(motions, keys, 40).generic.size * 4 * (3 + 4 * motions[0].skeleton.joint_count) * 4
    monkeypatch.setattr(blend_module, "MAX_GRID_BYTES", needed - 1)
    with pytest.raises(ValueError, match="4 examples at 121 samples each"):
        GenericGrid(motions, keys, 40)
    monkeypatch.setattr(blend_module, "MAX_GRID_BYTES", needed)
    assert GenericGrid(motions, keys, 40).poses.shape[:2] == (121, 4)
    with pytest.raises(ValueError, match="2 numbers for 3 keytime intervals"):
        GenericGrid(motions, keys, [40, 40])
