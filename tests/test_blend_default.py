"""The fast (grid) path against the exact path on the built-in `default` library, and the fast path's
arrays: shared by the mirrored foot, within their memory budget."""

from __future__ import annotations

import numpy as np

from engine import quat

# Stated bound of the fast path against the exact path on the default library (at most 1e-3 rad, 1 mm).
FAST_BOUND_RAD = 1e-3
FAST_BOUND_M = 1e-3
FAST_ARRAYS_BUDGET_BYTES = 60e6  # both feet together


def probe_points(lib, count: int = 5) -> np.ndarray:
    """The typical point, both corners of the domain and random points inside it (library order)."""
    lo = np.array([p.min for p in lib.parameters])
    hi = np.array([p.max for p in lib.parameters])
    typical = np.array([p.typical for p in lib.parameters])
    inside = lo + (hi - lo) * np.random.default_rng(31).random((count, lo.size))
    return np.vstack([typical, lo, hi, inside])


def test_fast_path_is_within_the_stated_bound_of_the_exact_path(default_library):
    lib = default_library
    rng = np.random.default_rng(7)
    worst_rad = worst_m = 0.0
    for point in probe_points(lib):
        params = dict(zip(lib.parameter_names, point))
        for foot in ("left", "right"):
            exact, fast = lib.blend(params, foot, exact=True), lib.blend(params, foot)
            np.testing.assert_allclose(fast.keytimes, exact.keytimes, atol=1e-12)
            k0, k3 = exact.keytimes[0], exact.keytimes[-1]
            times = np.concatenate([exact.frame_times(240.0), rng.uniform(k0, k3, 400)])
            (re, qe), (rf, qf) = exact.sample(times), fast.sample(times)
            worst_rad = max(worst_rad, float(quat.angle_between(qe, qf).max()))
            worst_m = max(worst_m, float(np.linalg.norm(re - rf, axis=-1).max()))
    print(f"default library, fast vs exact: {worst_rad:.2e} rad, {worst_m * 1e3:.3f} mm")
    assert worst_rad <= FAST_BOUND_RAD and worst_m <= FAST_BOUND_M, (worst_rad, worst_m)


def test_mirrored_foot_shares_the_fast_arrays_and_they_fit_the_budget(default_library):
    left, right = (default_library._feet[f].grid for f in ("left", "right"))
    assert right.poses is left.poses and right.columns is not None and left.columns is None
    assert left.poses.dtype == np.float32
    assert left.nbytes <= FAST_ARRAYS_BUDGET_BYTES
    # the shared arrays give the mirror image: a step and its mirror agree joint for joint
    params = {"forward_m": 0.6, "lateral_m": 0.2, "turn_deg": 15.0}
    t = default_library.blend(params, "left").frame_times(60)
    (rl, ql), (rr, qr) = default_library.blend(params, "left").sample(t), default_library.blend(params, "right").sample(t)
    names = default_library.skeleton.names
    partner = [names.index(n.replace("Left", "#").replace("Right", "Left").replace("#", "Right")) for n in names]
    np.testing.assert_allclose(rr, rl * [-1.0, 1.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(quat.angle_between(qr, ql[:, partner] * [1.0, -1.0, -1.0, 1.0]), 0.0, atol=1e-6)


def test_blending_steps_together_gives_each_step_as_blended_alone(default_library):
    lib = default_library
    points = probe_points(lib, 6)
    params = [dict(zip(lib.parameter_names, p)) for p in points]
    rng = np.random.default_rng(3)
    for foot in ("left", "right"):
        together = lib.blend_steps(params, foot)
        alone = [lib.blend(p, foot) for p in params]
        np.testing.assert_allclose(together.keytimes, [b.keytimes for b in alone], rtol=1e-12)
        # frames of every step shuffled together, with times before K0 and after K_last (held end poses)
        step = rng.permutation(np.repeat(np.arange(len(params)), 30))
        k = together.keytimes[step]
        times = k[:, 0] + (k[:, -1] - k[:, 0]) * rng.uniform(-0.1, 1.1, step.size)
        root, rot = together.sample(step, times)
        for s, blend in enumerate(alone):
            rows = step == s
            r, q = blend.sample(times[rows])
            np.testing.assert_allclose(root[rows], r, atol=1e-9)
            np.testing.assert_allclose(quat.angle_between(rot[rows], q), 0.0, atol=1e-6)
        assert len(together) == len(params)


def test_a_share_toward_another_step_is_the_blend_of_the_mixed_weights(default_library):
    # sample(step, times, toward, share): the weights that share of the way from the step's to the other's, at
    # the step's generic time (how a walk's step starts from the previous step's parameters)
    from engine.timewarp import generic_time, generic_time_inverse

    lib = default_library
    points = probe_points(lib, 2)
    fast = lib._interp("right").fast
    w = fast.weights(points[[1, 4]])  # a domain corner and a point inside
    blends = fast.grid.blend_steps(w)
    rng = np.random.default_rng(5)
    k = blends.keytimes[0]
    times = np.sort(rng.uniform(k[0], k[-1], 24))
    share = np.concatenate([[0.0, 1.0], rng.uniform(0.0, 1.0, 22)])
    root, rot = blends.sample(np.zeros(24, int), times, np.ones(24, int), share)
    g = generic_time(times, k)
    for i in range(24):
        mixed = fast.grid.blend((1.0 - share[i]) * w[0] + share[i] * w[1])
        r, q = mixed.sample(generic_time_inverse(g[i:i + 1], mixed.keytimes))
        np.testing.assert_allclose(root[i], r[0], atol=2e-6)
        assert quat.angle_between(rot[i], q[0]).max() <= 2e-5
    # the ends are the two steps themselves, at the same generic time
    own, _ = blends.sample(np.zeros(1, int), times[:1])
    np.testing.assert_allclose(root[0], own[0], atol=1e-9)
    other, _ = blends.sample(np.ones(1, int), generic_time_inverse(g[1:2], blends.keytimes[1]))
    np.testing.assert_allclose(root[1], other[0], atol=2e-6)
    assert np.abs(root[2:] - root[2:].mean(axis=0)).max() > 1e-3  # the shares do change the poses
