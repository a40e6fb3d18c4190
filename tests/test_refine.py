"""Pseudo-example refinement on a non-walking family (a 2-joint reach) whose plain interpolation is off."""

from __future__ import annotations

import numpy as np

from engine.library import Library
from engine.refine import RefineSettings, halton_points, refine, solve_realising_point
from engine.weights import CardinalWeights
from interp_toys import REACH_PARAMETERS, HandPositionMeasure, arm_skeleton, reach_examples


def reach_library(**kw):
    return Library.build("reach", "Reach", arm_skeleton(), reach_examples(4), REACH_PARAMETERS, mirror=False,
                         error_measure=HandPositionMeasure(), **kw)


def test_refinement_lowers_the_max_error_of_a_visibly_off_library():
    lib = reach_library()
    info = lib.interpolation
    print({k: info[k] for k in ("max_error_before", "max_error_after", "mean_error_before", "mean_error_after",
                                "pseudo_example_count")})
    assert info["max_error_before"] > 0.05  # blending joint angles misses the target visibly (>5 % of the range)
    assert info["max_error_before"] > info["max_error_after"]
    assert info["mean_error_before"] > info["mean_error_after"]
    assert info["pseudo_example_count"] == len(lib.pseudo_examples["left"]) > 0
    # each pseudo-example's blend realises its point; the examples keep w = δ
    measure = HandPositionMeasure()
    scale = np.array([0.7, 0.33])
    for pe in lib.pseudo_examples["left"]:
        step = lib.blend(dict(zip(lib.parameter_names, pe.params)), "left")
        root, rot = step.sample(step.keytimes[-1:])
        hand = measure(lib.skeleton, "left", root, rot, lib.parameter_names)
        assert np.linalg.norm((hand - pe.params) / scale) < 0.5 * info["max_error_before"]
    w = np.array([dict(lib.weights(dict(zip(lib.parameter_names, e.params)), "left"))[e.name] for e in lib.examples])
    np.testing.assert_allclose(w, 1.0, atol=1e-9)


def test_refinement_is_deterministic():
    a, b = reach_library(), reach_library()
    assert np.array_equal(a._feet["left"].pseudo_points, b._feet["left"].pseudo_points)
    assert a.interpolation["max_error_after"] == b.interpolation["max_error_after"]


def test_budget_and_tolerance_stop_refinement():
    assert reach_library(refine_settings=RefineSettings(max_pseudo_examples=2)).interpolation["pseudo_example_count"] <= 2
    assert reach_library(refine_settings=RefineSettings(tolerance=10.0)).interpolation["pseudo_example_count"] == 0


def test_refine_on_an_analytic_parameter_map():
    # realised(w) = cubic distortion of the linear blend of the points; refine must reduce the error
    p = halton_points(np.zeros(2), np.ones(2), 12, skip=1)

    def realised(w):
        x = w @ p
        return x + 0.15 * np.sin(3 * x)

    res = refine(p, realised, np.zeros(2), np.ones(2), RefineSettings(max_pseudo_examples=10))
    assert res.report["max_error_after"] < res.report["max_error_before"]
    target = np.array([0.4, 0.6])
    x, err = solve_realising_point(CardinalWeights.fit(p), realised, target, 8)
    assert err < 1e-6


def test_walking_library_refines_with_the_walking_measure_and_mirrors():
    from engine.library import Example, ParameterSpec
    from engine.procedural import ANKLE_HEIGHT, HUMANOID_RIG, generate_step, humanoid_skeleton

    examples = []
    for i, (f, t) in enumerate((f, t) for f in (0.3, 0.6, 0.9) for t in (-40.0, 0.0, 40.0)):
        motion, keys = generate_step({"forward_m": f, "turn_deg": t}, "left", 30.0)
        examples.append(Example(f"w{i}", "left", np.array([f, t]), keys, motion))
    specs = [ParameterSpec("forward_m", "m", 0.3, 0.9, 0.6), ParameterSpec("turn_deg", "deg", -40.0, 40.0, 0.0)]
    lib = Library.build("walk9", "Walk", humanoid_skeleton(), examples, specs, HUMANOID_RIG, ankle_height=ANKLE_HEIGHT)
    info = lib.interpolation
    print({k: info[k] for k in ("max_error_before", "max_error_after", "mean_error_before", "mean_error_after")})
    assert info["feet"]["left"]["refined"] and info["feet"]["right"]["mirrored_from"] == "left"
    assert info["max_error_before"] > info["max_error_after"]
    # the right foot's blend is the mirror image of the left one's, so it measures the same
    from engine.gait import measure_step

    p = {"forward_m": 0.45, "turn_deg": 25.0}
    got = {}
    for foot in ("left", "right"):
        step = lib.blend(p, foot, exact=True)
        got[foot] = measure_step(step.to_motion(60), step.keytimes - step.keytimes[0], HUMANOID_RIG, foot, ANKLE_HEIGHT)
    np.testing.assert_allclose(got["left"], got["right"], atol=1e-6)
