"""engine.steps: the footprints around one step, the terrain of their levels, and a step cut out of its walk."""

from __future__ import annotations

import numpy as np
import pytest

from engine.gait import other_foot, step_footprints, step_parameters
from engine.footsteps import WalkError, hard_limits
from engine.steps import footprint_terrain, planted_step

NAMES = ("forward_m", "lateral_m", "rise_m", "turn_deg")
POINTS = [dict(zip(NAMES, p)) for p in ([0.62, 0.18, 0.1, -43.8], [0.4, 0.3, -0.25, 20.0], [0.7, 0.12, 0.0, 0.0])]


@pytest.mark.parametrize("foot", ["left", "right"])
def test_footprints_are_the_steady_state_walk_around_the_step(foot):
    for params in POINTS:
        behind, stance, landing = step_footprints(params, foot)
        assert np.allclose(stance[0], 0.0) and stance[1] == 0.0
        want = [params[n] for n in NAMES]
        assert np.allclose(step_parameters(stance[0], stance[1], landing[0], landing[1], foot), want)
        # the step before is the same step by the other foot, landing on the stance footprint
        assert np.allclose(step_parameters(behind[0], behind[1], stance[0], stance[1], other_foot(foot)), want)


def test_terrain_takes_the_level_of_the_nearest_foot():
    prints = step_footprints({"forward_m": 0.6, "lateral_m": 0.2, "rise_m": 0.15, "turn_deg": 10.0}, "left")
    terrain = footprint_terrain(prints, foot_centre_m=0.07)
    for position, _ in prints:
        assert terrain.height(position[0], position[2]) == pytest.approx(position[1])
    ridge = footprint_terrain(prints, ((0.1, 0.3), 0.4), foot_centre_m=0.07)
    assert ridge.height(0.1, 0.3) == pytest.approx(0.4) and ridge.height(0.1, 0.5) < 0.2


def test_planted_step_frames_keytimes_and_raw_option(default_library):
    fps = default_library.fps
    for params in POINTS:
        blend = default_library.blend(params, "left")
        motion, keytimes, info = planted_step(default_library, params, "left", fps)
        assert np.allclose(keytimes, blend.keytimes - blend.keytimes[0])  # frames start on the heel strike
        assert motion.frame_count in (round(blend.duration * fps) + 1, round(blend.duration * fps) + 2)
        assert info["clamped"] is False and len(info["footprints"]) == 3
        assert info["metrics"]["unreachable"] == []
        raw, raw_keys, raw_info = planted_step(default_library, params, "left", fps, foot_locking=False)
        expected = blend.to_motion(fps)
        assert np.array_equal(raw.rotations, expected.rotations) and np.allclose(raw_keys, keytimes)
        assert raw_info["footprints"] is None


def test_out_of_domain_parameters_are_clamped(default_library):
    forward = default_library.parameters[0]
    motion, _, info = planted_step(default_library, {forward.name: forward.max + 0.3}, "right", 30)
    assert info["clamped"] is True and info["params"][forward.name] == pytest.approx(forward.max)
    assert info["requested"][forward.name] == pytest.approx(forward.max + 0.3)
    assert motion.fps == 30


@pytest.mark.parametrize("foot_locking", [True, False])
def test_parameters_no_step_can_take_are_refused_as_in_a_walk(default_library, foot_locking):
    limits = hard_limits(default_library)
    for params, field in (({"forward_m": limits["forward_m"][1] + 0.01}, "params.forward_m"),
                          ({"rise_m": limits["rise_m"][0] - 0.01}, "params.rise_m"),
                          ({"turn_deg": 720.0}, "params.turn_deg"),
                          ({"forward_m": 1.3, "lateral_m": 0.6}, "params")):  # each in reach, 1.43 m apart
        with pytest.raises(WalkError) as refused:
            planted_step(default_library, params, "left", 30, foot_locking=foot_locking)
        assert [e["field"] for e in refused.value.errors] == [field]
    # at the limits, the step is taken (clamped)
    _, _, info = planted_step(default_library, {"rise_m": limits["rise_m"][0]}, "left", 30, foot_locking=foot_locking)
    assert info["clamped"] is True


def test_a_value_just_past_a_limit_is_shown_apart_from_it():
    from engine.text import against

    assert against(1.8004, -0.3, 1.8) == "1.8004" and against(1.9, -0.3, 1.8) == "1.9"
    assert against(0.29996, 0.3, 0.9) == "0.29996" and against(1.8, 1.8) == "1.8"  # (equal: nothing to tell apart)
    assert against(0.714321, 0.71432) == "0.714321"  # (0.7143 would lie below the limit, the value above it)
