"""Walk synthesis: validation, timing on one clock, streaming, and quality on every example course,
measured from the output frames by forward kinematics (not from the reported metrics)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from engine import quat
from engine import walk as walk_module
from engine.humanoid import HEEL_POINT
from engine.feet import library_legs
from engine.footsteps import WalkError, parse_footstep, step_span_limit
from engine.limits import MAX_FOOTSTEPS
from engine.terrain import Terrain
from engine.walk import (WalkSynthesizer, carry_over_strength, iter_walk, offset_smoothing, pace_agreement, plan_walk,
                         synthesize_walk)
from engine.gait import FEET, other_foot
from engine.walklock import MAX_DROP_OF_LEG
from walk_support import (course_names, global_positions, library, load_course, rolloff_slides, rough_course,  # noqa: F401 (fixture)
                          crossing_over, pelvis_sway, stairs_course, swing_gaps, turning_back, turning_on_the_spot,
                          wall_course)

COURSES = course_names()


def straight(n=6, step=0.65, width=0.1, y=0.0):
    return [
        {"foot": "left" if i % 2 == 0 else "right", "position": [width if i % 2 == 0 else -width, y, step * i],
         "yaw_deg": 0.0}
        for i in range(n)
    ]


def errors_of(call) -> list[dict]:
    with pytest.raises(WalkError) as err:
        call()
    assert err.value.errors, "a WalkError always lists its errors"
    return err.value.errors


@pytest.fixture(scope="session")
def course_walks(library):
    """Every example course, with and without foot locking (synthesised once per session)."""
    out = {}
    for name in COURSES:
        course = load_course(name)
        for locking in (True, False):
            out[name, locking] = synthesize_walk(library, course["footsteps"], fps=course.get("fps", 60),
                                                 foot_locking=locking, terrain=course.get("terrain"))
    return out


# ------------------------------------------------------------------------------------ validation


def test_too_few_and_too_many_footsteps_are_refused(library):
    e = errors_of(lambda: synthesize_walk(library, straight(2)))
    assert e[0]["footstep"] is None and e[0]["field"] == "footsteps" and "2 footsteps" in e[0]["message"]
    e = errors_of(lambda: synthesize_walk(library, straight(MAX_FOOTSTEPS + 1, step=0.5)))
    assert e[0]["field"] == "footsteps" and str(MAX_FOOTSTEPS) in e[0]["message"]


def test_every_bad_field_is_named_with_its_footstep(library):
    steps = straight(6)
    steps[1]["position"] = [0.0, float("nan"), 0.6]
    steps[2]["yaw_deg"] = float("inf")
    steps[3]["foot"] = "middle"
    steps[4]["position"] = [1.0, 2.0]
    steps[5]["position"] = [1e15, 0.0, 3.5]  # finite, but no walk goes there (footprints would lose centimetres)
    e = errors_of(lambda: synthesize_walk(library, steps))
    got = {(x["footstep"], x["field"]) for x in e}
    assert got == {(1, "position"), (2, "yaw_deg"), (3, "foot"), (4, "position"), (5, "position")}
    assert "beyond" in next(x["message"] for x in e if x["footstep"] == 5)


def test_feet_must_alternate(library):
    steps = straight(5)
    steps[3]["foot"] = "left"
    steps[3]["position"][0] = 0.1
    e = errors_of(lambda: synthesize_walk(library, steps))
    assert [(x["footstep"], x["field"]) for x in e if x["field"] == "foot"][:1] == [(3, "foot")]
    assert "alternate" in e[0]["message"]


def test_impossible_steps_are_errors_naming_the_footstep(library):
    steps = straight(5)
    steps[3]["position"][2] = steps[2]["position"][2] + 3.0  # 3 m in one step
    steps[4]["position"][2] = steps[3]["position"][2] + 0.6
    e = errors_of(lambda: synthesize_walk(library, steps))
    assert any(x["footstep"] == 3 and "impossible" in x["message"] for x in e)
    steps = straight(4)
    steps[2]["yaw_deg"] = 150.0
    e = errors_of(lambda: synthesize_walk(library, steps))
    assert any(x["footstep"] == 2 and x["field"] == "yaw_deg" for x in e)
    # a step exactly at a limit (its length measured from positions, with rounding) is allowed, a little more is not
    most = step_span_limit(library)
    for over, allowed in ((0.0, True), (0.01, False)):
        steps = straight(5)
        for i in (3, 4):
            steps[i]["position"][2] = steps[i - 1]["position"][2] + (np.sqrt(most**2 - 0.2**2) + over if i == 3 else 0.6)
        steps[3]["position"][0] = steps[2]["position"][0] - 0.2  # (the feet 0.2 m apart sideways)
        if allowed:
            assert synthesize_walk(library, steps).steps[2]["clamped"]
        else:
            assert [x["footstep"] for x in errors_of(lambda: synthesize_walk(library, steps))] == [3]


def test_out_of_domain_steps_are_clamped_and_flagged_or_strict_errors(library):
    steps = straight(6)
    steps[2]["position"][2] = steps[1]["position"][2] + 1.05  # longer than the domain's 0.9 m
    for i in range(3, 6):
        steps[i]["position"][2] = steps[i - 1]["position"][2] + 0.65
    steps[4]["position"][1] = 0.4  # a 0.4 m rise, the domain stops at 0.3
    walk = synthesize_walk(library, steps)
    flagged = [s["footstep"] for s in walk.steps if s["clamped"]]
    assert flagged == [2, 4, 5]  # 5 comes back down 0.4 m
    assert walk.steps[1]["params"]["forward_m"] == pytest.approx(max(p.max for p in library.parameters if p.name == "forward_m"))
    e = errors_of(lambda: synthesize_walk(library, steps, strict=True))
    assert sorted(x["footstep"] for x in e) == [2, 4, 5]
    assert all("strict" in x["message"] for x in e)


def test_missing_heights_come_from_the_terrain_or_zero(library):
    steps = straight(4)
    for s in steps:
        s["position"][1] = None
    terrain = {"heightfield": {"origin": [-1.0, -1.0], "cell_m": 1.0, "heights": [[0.05, 0.05], [0.05, 0.05]]}}
    walk = synthesize_walk(library, steps, terrain=terrain)
    assert [f["position"][1] for f in walk.footsteps] == pytest.approx([0.05] * 4)
    walk = synthesize_walk(library, steps)
    assert [f["position"][1] for f in walk.footsteps] == [0.0] * 4


def test_bad_terrain_and_fps_are_named(library):
    e = errors_of(lambda: synthesize_walk(library, straight(4), terrain={"heightfield": {"origin": [0, 0], "cell_m": -1, "heights": [[0]]}}))
    assert e[0]["field"] == "terrain.heightfield.cell_m"
    e = errors_of(lambda: synthesize_walk(library, straight(4), fps=0))
    assert e[0]["field"] == "fps"


def test_integers_too_large_for_a_float_are_named_not_a_crash(library):
    # what json.loads makes of a 400-digit literal: np.isfinite raised TypeError, float() OverflowError
    huge = 10**400
    for change, field in [(lambda s: s[1].update(yaw_deg=huge), "yaw_deg"), (lambda s: s[2]["position"].__setitem__(0, huge), "position")]:
        steps = straight(4)
        change(steps)
        assert [(x["footstep"], x["field"]) for x in errors_of(lambda: synthesize_walk(library, steps))] == [(int(field == "position") + 1, field)]
    assert errors_of(lambda: synthesize_walk(library, straight(4), fps=huge))[0]["field"] == "fps"
    for heightfield, field in [({"origin": [huge, 0]}, "terrain.heightfield.origin[0]"), ({"cell_m": huge}, "terrain.heightfield.cell_m"),
                               ({"heights": [[0, huge], [0, 0]]}, "terrain.heightfield.heights[0][1]")]:
        terrain = {"heightfield": {"origin": [0, 0], "cell_m": 0.5, "heights": [[0, 0], [0, 0]], **heightfield}}
        assert errors_of(lambda: synthesize_walk(library, straight(4), terrain=terrain))[0]["field"] == field


def test_a_step_on_the_domains_edge_is_no_clamp_even_strict(library):
    # 0.3 m ahead is the domain's shortest step; measured from the footprints it is 0.30000000000000004 or
    # 0.29999999999999993 m, and strict walks refused the second as outside [0.3, 0.9]
    steps = straight(3, step=0.3)
    for s in steps:
        s["position"][2] += 0.1
    walk = synthesize_walk(library, steps, strict=True)
    assert [s["clamped"] for s in walk.steps] == [False, False]
    assert min(s["requested"]["forward_m"] for s in walk.steps) < 0.3  # the rounding is really there


footstep_value = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.none(), st.text(max_size=3))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(index=st.integers(0, 5), field=st.sampled_from(["foot", "position", "yaw_deg", "swap"]), data=st.data())
def test_property_invalid_courses_get_an_error_naming_the_footstep(library, index, field, data):
    steps = straight(6)
    if field == "foot":
        steps[index]["foot"] = data.draw(st.text(max_size=5).filter(lambda s: s not in ("left", "right")))
    elif field == "position":
        bad = data.draw(st.one_of(st.just(float("nan")), st.just(float("inf")), st.text(max_size=2)))
        steps[index]["position"][data.draw(st.sampled_from([0, 2]))] = bad
    elif field == "yaw_deg":
        # (1e300 degrees is no heading: the error blamed the next footstep's position, a step back from this one)
        steps[index]["yaw_deg"] = data.draw(st.one_of(st.just(float("nan")), st.just(-float("inf")), st.none(), st.text(max_size=2),
                                                      st.floats(1.0e6 + 1.0, 1e300).map(lambda v: v if index % 2 else -v)))
    else:
        index = max(index, 1)
        steps[index]["foot"] = steps[index - 1]["foot"]
        field = "foot"
    e = errors_of(lambda: synthesize_walk(library, steps))
    assert any(x["footstep"] == index and x["field"] == field for x in e)


# ------------------------------------------------------------------------------------ timing


@pytest.mark.parametrize("fps", [60, 37, 24, 1])
def test_one_clock_no_dropped_or_doubled_time(library, fps):
    steps = straight(7)
    steps[3]["position"][2] += 0.1  # uneven step durations
    walk = synthesize_walk(library, steps, fps=fps, foot_locking=False)
    starts = [s["start_frame"] for s in walk.steps]
    durations = np.array([s["duration_s"] for s in walk.steps])
    boundaries = np.concatenate([[0.0], np.cumsum(durations)])
    # each step owns exactly the frames k whose time k/fps lies in [T_i, T_i+1); the last frame closes the walk
    np.testing.assert_array_equal(starts, np.ceil(boundaries[:-1] * fps - 1e-9).astype(int))
    assert walk.motion.frame_count == int(np.ceil(boundaries[-1] * fps - 1e-9)) + 1
    for a, b in zip(walk.steps[:-1], walk.steps[1:]):
        assert b["start_frame"] == a["end_frame"] + 1
    # (a step shorter than a frame's time owns none, at 1 fps: its end_frame is start_frame - 1)
    assert all(s["end_frame"] >= s["start_frame"] - 1 for s in walk.steps)
    assert walk.steps[-1]["end_frame"] == walk.motion.frame_count - 1
    assert walk.motion.fps == fps


def _join_jumps(walk) -> tuple[float, float]:
    """The root's fastest move at a join over its median speed; the fastest joint turn at a join over inside steps'."""
    speed = np.linalg.norm(np.diff(walk.motion.root_positions, axis=0), axis=-1) * walk.motion.fps
    joins = [s["start_frame"] - 1 for s in walk.steps[1:]]
    ang = walk.motion.turn_speeds().max(axis=1)
    return speed[joins].max() / np.median(speed), ang[joins].max() / np.delete(ang, joins).max()


def test_offset_smoothing_leaves_no_jump_at_joins(library, monkeypatch):
    steps = straight(8)
    for i, s in enumerate(steps):  # a varied walk so consecutive steps really differ
        s["position"][2] += 0.08 * np.sin(1.7 * i)
        s["yaw_deg"] = 8.0 * np.sin(1.3 * i)
    root, turn = _join_jumps(synthesize_walk(library, steps, foot_locking=False))
    assert root < 1.5 and turn <= 1.0, (root, turn)
    # the smoothing alone, without the carry-over that starts each step from the one before's parameters
    monkeypatch.setattr(walk_module, "carry_over_strength", lambda params, previous: np.zeros(len(params)))
    root, turn = _join_jumps(synthesize_walk(library, steps, foot_locking=False))
    assert root < 1.5 and turn <= 1.0, (root, turn)
    # and without either, the joins jump (5.9x the root's median speed, 1.1x the fastest turn inside)
    root, turn = _join_jumps(synthesize_walk(library, steps, foot_locking=False, blend_window_s=1e-4))
    assert root > 3.0 and turn > 1.0, (root, turn)


def test_turning_in_place_has_no_pop_at_toe_off(library):
    # 45 degrees a footstep on the spot: every step at the corner of the library's domain (0.3 m, turning 45
    # degrees inward). Its examples' swing feet passed the stance foot 3 % into the flight and half-way: blended,
    # that phase lasted 10 ms and a joint turned at 1,070 deg/s at 240 fps (1,205 with locking).
    steps = turning_on_the_spot()
    free = synthesize_walk(library, steps, fps=240, foot_locking=False).motion.turn_speeds().max()
    locked = synthesize_walk(library, steps, fps=240).motion.turn_speeds().max()
    assert free < 500.0 and locked < 800.0, (free, locked)


@pytest.mark.parametrize("course", ["turning on the spot", "turning back in two footsteps"])
def test_a_foot_turned_by_the_lock_turns_its_leg_not_its_ankle(library, course):
    # Turning 45 or 90 degrees a footstep, the lock turns each foot far from its blend (which turns at most 45
    # degrees, from a zig-zag's footprint). Set on the shin as it was, the ankle twisted 55 and 45 degrees about it.
    steps = turning_on_the_spot() if course == "turning on the spot" else turning_back(2)
    motion = synthesize_walk(library, steps).motion
    for leg in library_legs(library).values():
        shin = motion.skeleton.offsets[leg.ankle] / np.linalg.norm(motion.skeleton.offsets[leg.ankle])
        twist = np.degrees(np.abs(quat.twist_angle(motion.rotations[:, leg.ankle], shin)))
        assert twist.max() < 15.0, (leg.foot, twist.max())


@pytest.mark.parametrize("fps", [60, 120])
def test_a_leg_turned_past_a_right_angle_about_itself_does_not_flip_its_knee(library, fps):
    # 0.3 m up onto a footprint turned 45 degrees in (clamped, from a 60 degree turn before it): the lock twists the
    # right foot 92 degrees about the leg. Handed to the IK as a pole turned as far, the knee's bend flipped past
    # 90 degrees and back, 180 degrees in a frame (10,771 deg/s at 60 fps).
    steps = [{"foot": "right", "position": [1.9776, 0.0, 5.1357], "yaw_deg": -30.0},
             {"foot": "left", "position": [1.8776, 0.3, 5.4357], "yaw_deg": 30.0},
             {"foot": "right", "position": [1.7508, 0.6, 5.6125], "yaw_deg": 75.0}]
    assert synthesize_walk(library, steps, fps=fps).motion.turn_speeds().max() < 800.0


@pytest.mark.parametrize("fps", [60, 120])
def test_a_leg_whose_knee_direction_passes_its_hip_ankle_line_does_not_spin(library, fps):
    # A 1.05 m stride 0.3 m down, then a crossed step 0.25 m back up onto the first level: the swing thigh's knee
    # direction passed within a degree of the hip-to-ankle line, swapped sides, and the leg spun half round about
    # it and back in a frame (6,028 deg/s at 60 fps, 16,605 at 120).
    steps = [{"foot": "left", "position": [1.0957, 0.0, 0.5055], "yaw_deg": 81.63},
             {"foot": "right", "position": [2.1381, -0.3, 0.6336], "yaw_deg": 81.63},
             {"foot": "left", "position": [1.8762, 0.0, 0.6962], "yaw_deg": 81.63}]
    assert synthesize_walk(library, steps, fps=fps).motion.turn_speeds().max() < 800.0


def test_velocity_ease_adds_a_velocity_at_the_start_and_nothing_after_its_window():
    from engine.walk import velocity_ease

    w, h = np.array([0.6]), 1e-6
    s = np.array([0.0, h, 0.6 - h, 0.6, 0.9])
    g = velocity_ease(s, np.repeat(w, s.size))
    assert g[0] == 0.0 and g[1] / h == pytest.approx(1.0, abs=1e-5)  # g(0) = 0, g'(0) = 1
    assert g[3] == 0.0 and g[4] == 0.0 and g[2] / h < 1e-5  # g(w) = 0, g'(w) = 0, and nothing after


def test_offset_smoothing_is_the_seed_formula_on_root_and_rotations():
    # M'(t) = f(s)·D + M(t): f = 1 gives the previous step's end pose, f = 0 the step's own, f = 1/2 half the offset
    rng = np.random.default_rng(3)
    own_root, prev_root = rng.normal(size=(2, 3))
    own_rot, prev_rot = quat.normalize(rng.normal(size=(2, 5, 4)))
    fade = np.array([1.0, 0.5, 0.0])
    step = np.zeros(3, dtype=int)
    d_rot = quat.mul(prev_rot, quat.inv(own_rot))  # (J, 4): one step's offset per joint
    root, rot = offset_smoothing(np.tile(own_root, (3, 1)), np.tile(own_rot, (3, 1, 1)), (prev_root - own_root)[None],
                                 d_rot[None], fade, step)
    np.testing.assert_allclose(root, own_root + fade[:, None] * (prev_root - own_root), atol=1e-12)
    np.testing.assert_allclose(quat.angle_between(rot[0], prev_rot), 0.0, atol=1e-7)
    np.testing.assert_array_equal(rot[2], own_rot)
    half = quat.slerp(quat.identity(5), quat.align_hemisphere(d_rot, quat.identity()), np.full(5, 0.5))
    np.testing.assert_allclose(quat.angle_between(rot[1], quat.mul(half, own_rot)), 0.0, atol=1e-7)
    # halfway in angle, joint by joint
    np.testing.assert_allclose(quat.angle_between(rot[1], own_rot), quat.angle_between(rot[1], prev_rot), atol=1e-7)


# ------------------------------------------------------------------------------------ streaming


def test_a_walk_planned_beforehand_is_the_walk_of_its_footsteps(library):
    steps = straight(6)
    planned = plan_walk(library, steps, fps=50, max_frames=10_000)
    walk, direct = synthesize_walk(library, planned), synthesize_walk(library, steps, fps=50)
    np.testing.assert_array_equal(walk.motion.rotations, direct.motion.rotations)
    assert walk.motion.fps == 50 and planned.frames == walk.motion.frame_count
    with pytest.raises(ValueError, match="fps, strict and terrain"):
        synthesize_walk(library, planned, fps=60)  # (which fps would it be?)
    with pytest.raises(WalkError, match="more than the 100 allowed"):
        plan_walk(library, steps, fps=50, max_frames=100)


def test_chunks_concatenate_to_the_walk_and_the_last_carries_metrics(library):
    steps = straight(6)
    chunks = list(iter_walk(library, steps, fps=50))
    walk = synthesize_walk(library, steps, fps=50)
    root = np.concatenate([c.root_positions for c in chunks])
    np.testing.assert_allclose(root, walk.motion.root_positions, atol=1e-12)
    assert [c.footstep for c in chunks if len(c.root_positions)] == [s["footstep"] for s in walk.steps]
    assert chunks[-1].metrics is not None and all(c.metrics is None for c in chunks[:-1])
    assert chunks[0].start_frame == 0 and chunks[1].start_frame == len(chunks[0].root_positions)


def test_a_stream_that_starts_soon_gives_the_same_walk(library, monkeypatch):
    import engine.walk as walk_module

    steps = straight(12)
    batches = []
    add_planned = walk_module.WalkSynthesizer.add_planned

    def recording(self, footsteps, plans, last=False):
        batches.append(len(plans))
        return add_planned(self, footsteps, plans, last)

    monkeypatch.setattr(walk_module.WalkSynthesizer, "add_planned", recording)
    chunks = list(iter_walk(library, steps, first_chunk_soon=True))
    assert batches == [1, 2, 4, 4]  # the first step alone, then doubling batches
    reference = synthesize_walk(library, steps)
    np.testing.assert_allclose(np.concatenate([c.rotations for c in chunks]), reference.motion.rotations, atol=1e-9)
    np.testing.assert_allclose(np.concatenate([c.root_positions for c in chunks]), reference.motion.root_positions, atol=1e-9)


def test_live_footsteps_are_causal_and_give_the_same_walk(library):
    steps = straight(6)
    seen = []

    def arriving():
        for s in steps:
            seen.append(s)
            yield s

    stream = iter_walk(library, arriving(), fps=60)
    first = next(stream)
    assert first.footstep == 1 and len(seen) == 2  # step 1 needs footsteps 0 and 1 only
    walk = stream.walk()
    reference = synthesize_walk(library, steps, fps=60)
    np.testing.assert_allclose(walk.motion.rotations, reference.motion.rotations, atol=1e-9)
    # the same steps; durations to rounding (a batch's weights come from one matrix product, a live step's from its own)
    assert [{**st, "duration_s": None} for st in walk.steps] == [{**st, "duration_s": None} for st in reference.steps]
    assert [st["duration_s"] for st in walk.steps] == pytest.approx([st["duration_s"] for st in reference.steps], rel=1e-12)
    # on stairs too (root lowered to reach, feet lifted over the nosings)
    course = load_course("stairs")
    live = iter_walk(library, iter(course["footsteps"]), terrain=course["terrain"]).walk()
    whole = synthesize_walk(library, course["footsteps"], terrain=course["terrain"])
    np.testing.assert_allclose(live.motion.root_positions, whole.motion.root_positions, atol=1e-9)
    np.testing.assert_allclose(live.motion.rotations, whole.motion.rotations, atol=1e-9)


def bumpy_terrain(amplitude: float, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    return {"heightfield": {"origin": [-1.0, -1.0], "cell_m": 0.05, "heights": (amplitude * rng.standard_normal((81, 41))).tolist()}}


@pytest.mark.parametrize("steps, terrain, fps", [
    (straight(5, step=0.6), bumpy_terrain(0.01, 1), 30.0),  # a step's arrival chose its edge offset with the closing
    (straight(5, step=0.6), bumpy_terrain(0.05, 2), 60.0),  # frame among its rows: 0.26 rad apart in its last frames
    (straight(5, step=0.6), bumpy_terrain(0.01, 3), 120.0),  # (and the swing lift was smoothed across steps)
    (straight(3, step=1.2), None, 3.0),  # the floor under a long step's closing frame: 0.17 rad apart
    ([{"foot": "left", "position": [0.1, 0, 0], "yaw_deg": 0}, {"foot": "right", "position": [-0.13, -0.14, 0.6], "yaw_deg": 0},
      {"foot": "left", "position": [0.18, -0.22, 1.28], "yaw_deg": 0}, {"foot": "right", "position": [-0.06, -0.2, 1.91], "yaw_deg": 0},
      {"foot": "left", "position": [0.09, -0.13, 2.53], "yaw_deg": 0}], None, 1.0),  # steps without frames: the drop reset
    ([{"foot": "left" if i % 2 == 0 else "right", "position": [0.3 * (i // 2) + (0.1 if i % 2 == 0 else -0.05), 0, 0],
       "yaw_deg": 0} for i in range(8)], None, 60.0),  # strafing: each clamped step carried on from the one before
    (crossing_over(0.08, 7), None, 60.0),  # narrower and wider than the library's: each body carried across
    (crossing_over(-0.25, 7), None, 30.0),  # from where the step before's left it
])
def test_footstep_by_footstep_and_batch_by_batch_give_the_walk_of_one_batch(library, steps, terrain, fps):
    whole = synthesize_walk(library, steps, fps=fps, terrain=terrain)
    live = WalkSynthesizer(library, fps=fps, terrain=terrain)
    for f in steps:
        live.add(f)
    soon = iter_walk(library, steps, fps=fps, terrain=terrain, first_chunk_soon=True).walk()  # at 1 fps it raised IndexError
    for other in (live.walk(), soon):
        np.testing.assert_allclose(other.motion.root_positions, whole.motion.root_positions, atol=1e-9)
        np.testing.assert_allclose(other.motion.rotations, whole.motion.rotations, atol=1e-9)


def test_a_bad_live_footstep_is_refused_and_the_walk_goes_on(library):
    synth = WalkSynthesizer(library, fps=60)
    steps = straight(5)
    assert synth.add(steps[0]) is None
    synth.add(steps[1])
    with pytest.raises(WalkError) as err:
        synth.add({"foot": "right", "position": [0, 0, 1.3], "yaw_deg": 0})  # same foot twice
    assert err.value.errors[0]["footstep"] == 2
    for s in steps[2:]:
        chunk = synth.add(s)
        assert chunk.footstep == len(synth.footsteps) - 1
    walk = synth.walk()
    assert [s["footstep"] for s in walk.steps] == [1, 2, 3, 4]
    assert walk.motion.frame_count == walk.steps[-1]["end_frame"] + 1


@pytest.mark.parametrize("rise", [0.55, -0.55, 0.9])
def test_a_step_rising_or_falling_over_half_a_metre_is_refused(library, rise):
    # The domain widened by its width let the built-in library take +-0.9 m: 0.55 m down a joint turned at
    # 2,900-4,200 deg/s, 0.9 m down the footprints were missed by 67 mm.
    steps = straight(6)
    for s in steps[3:]:
        s["position"][1] = rise
    errors = errors_of(lambda: synthesize_walk(library, steps))
    assert [(e["footstep"], e["field"]) for e in errors] == [(3, "position")]
    assert "rise_m" in errors[0]["message"] and "-0.5 to 0.5 m" in errors[0]["message"]
    steps[3]["position"][1] = steps[4]["position"][1] = steps[5]["position"][1] = 0.45 * np.sign(rise)
    synthesize_walk(library, steps)  # within the limit: taken


def test_a_footstep_over_a_wall_no_step_clears_is_refused_and_the_walk_goes_on(library):
    # A wall 0.8 m tall between footprints 2 and 4: the leg cannot lift the foot over it (over 0.7 m, joints
    # turned at 2,300-5,400 deg/s; through a 3 m wall the foot went 1.4 m deep). Refused as an impossible step,
    # live and planned; a footstep short of the wall is taken instead.
    steps, terrain = wall_course(0.8, 0.1, "take-off")
    errors = errors_of(lambda: synthesize_walk(library, steps, terrain=terrain))
    assert [(e["footstep"], e["field"]) for e in errors] == [(4, "position"), (5, "position")]
    assert "footstep 2" in errors[0]["message"] and "rises 0.80 m" in errors[0]["message"]
    live = WalkSynthesizer(library, fps=60, terrain=terrain)
    for s in steps[:4]:
        live.add(s)
    with pytest.raises(WalkError) as err:
        live.add(steps[4])
    assert err.value.errors[0]["footstep"] == 4 and len(live.footsteps) == 4
    short_of_it = {**steps[4], "position": [steps[4]["position"][0], None, steps[3]["position"][2] + 0.1]}
    live.add(short_of_it)
    assert [s["footstep"] for s in live.walk().steps] == [1, 2, 3, 4]


def test_footprints_given_in_the_ground_are_refused_and_those_on_it_by_a_coarse_heightfield_are_taken(library):
    # Ground 0.3 m over footprints given at 0: each foot would stand in it, the swing foot kept over it climbing
    # out of a hole at every step (0.55 m down a joint turned at 2,000 deg/s). Each footstep is named.
    steps = [{"foot": "left" if i % 2 == 0 else "right", "position": [0.1 if i % 2 == 0 else -0.1, 0.0, 0.65 * i],
              "yaw_deg": 0.0} for i in range(6)]
    raised = lambda h, cell=0.1: {"heightfield": {"origin": [-1.0, -1.0], "cell_m": cell,  # noqa: E731
                                                  "heights": (h * np.ones((60, 20))).tolist()}}
    errors = errors_of(lambda: synthesize_walk(library, steps, terrain=raised(0.3)))
    assert [(e["footstep"], e["field"]) for e in errors] == [(i, "position") for i in range(6)]
    assert "0.3 m below the ground" in errors[0]["message"] and "y null" in errors[0]["message"]
    with pytest.raises(WalkError):  # live, too: the footstep is refused and the walk goes on without it
        WalkSynthesizer(library, fps=60, terrain=raised(0.3)).add(steps[0])
    synthesize_walk(library, steps, terrain=raised(0.04))  # soft ground: taken
    for ground, y in ((0.17, 0.12), (0.34, 0.29)):  # 5 cm exactly, whatever the rounding: taken
        parse_footstep({"foot": "left", "position": [0.1, y, 0.5], "yaw_deg": 0.0}, 0, Terrain.from_spec(raised(ground)))
    # sunk 0.3 m into a block 0.2 m deep, its toe tip off it: refused (it walked, the ankle in the block, 1,167 deg/s)
    block = Terrain(np.array([-1.0, 0.0]), 0.02, np.repeat(np.where((np.arange(200) >= 100) & (np.arange(200) < 110),
                                                                     0.3, 0.0)[:, None], 100, axis=1))
    sunk = {"foot": "left", "position": [0.1, 0.0, 2.1], "yaw_deg": 0.0}
    assert block.height(0.1, 2.1 + 0.17) == 0.0
    assert "0.3 m below the ground" in errors_of(lambda: parse_footstep(sunk, 3, block))[0]["message"]
    # A riser on 0.1 m cells is a ramp over a cell (bilinear): a footprint on the lower floor 3 cm short of it
    # lies 12 cm below the ground at its ankle, but its heel stands on the floor, so it is taken.
    riser = Terrain(np.array([-1.0, 0.0]), 0.1, np.repeat(np.where(np.arange(21) >= 10, 0.17, 0.0)[:, None], 20, axis=1))
    near = {"foot": "left", "position": [0.1, 0.0, 0.97], "yaw_deg": 0.0}
    assert riser.height(0.1, 0.97) > 0.1
    assert parse_footstep(near, 3, riser).position[1] == 0.0
    assert "below the ground" in errors_of(lambda: parse_footstep({**near, "position": [0.1, 0.0, 1.1]}, 3, riser))[0]["message"]


# ------------------------------------------------------------------------------------ quality per course


def foot_geometry(motion, library, foot):
    sk = motion.skeleton
    gp = global_positions(motion)
    ankle = gp[:, sk.index(library.rig[f"{foot}_ankle"])]
    toe_j = sk.index(library.rig[f"{foot}_toe"])
    toe = gp[:, toe_j]
    pts = [ankle, toe]
    if toe_j in sk.end_sites:
        grot = motion.global_transforms()[0]
        pts.append(toe + quat.mul_vec(grot[:, toe_j], sk.end_sites[toe_j]))
    return ankle, np.stack(pts, axis=1)


def mid_stance_frames(walk, j):
    """Frames of the flat middle of footprint j's stance: 30-60 % of the step that stands on it."""
    step = next(s for s in walk.steps if s["footstep"] == j + 1)
    a, b = step["start_frame"], step["end_frame"]
    return np.arange(a + int(np.ceil(0.3 * (b - a))), a + int(0.6 * (b - a)) + 1)


def footprint_planes(course) -> list[np.ndarray]:
    """Per footstep the slope (dy/dx, dy/dz) of the ground its foot stands on: the terrain's plane under the
    sole where there is one (level without a terrain)."""
    from engine.terrain import Terrain

    terrain = Terrain.from_spec(course.get("terrain"))
    return [parse_footstep(f, i, terrain).slope for i, f in enumerate(course["footsteps"])]


def height_above(points, target, slope):
    """Heights (...) of points (..., 3) above the plane of `slope` through the footprint `target`."""
    return points[..., 1] - target[1] - slope[0] * (points[..., 0] - target[0]) - slope[1] * (points[..., 2] - target[2])


def sole_ends_above_planes(walk, library, planes):
    """Per footstep j (but the last) whose plane is sloped: heights (F, 2) of the standing foot's heel and
    toe tip above that plane over its mid-stance frames."""
    geometry = {f: foot_geometry(walk.motion, library, f) for f in ("left", "right")}
    grot = walk.motion.global_transforms()[0]
    legs = library_legs(library)
    out = {}
    for j, fp in enumerate(walk.footsteps[:-1]):
        if not np.any(planes[j]):
            continue
        frames = mid_stance_frames(walk, j)
        ankle, pts = (g[frames] for g in geometry[fp["foot"]])
        leg = legs[fp["foot"]]
        heel = ankle + quat.mul_vec(grot[frames, leg.ankle], leg.heel_local)
        out[j] = height_above(np.stack([heel, pts[:, 2]], axis=1), np.array(fp["position"]), planes[j])
    return out


@pytest.mark.parametrize("name", COURSES)
def test_course_with_foot_locking_plants_every_foot(course_walks, library, name):
    walk = course_walks[name, True]
    planes = footprint_planes(load_course(name))
    geometry = {f: foot_geometry(walk.motion, library, f) for f in ("left", "right")}
    worst_h = worst_v = worst_skate = worst_yaw = 0.0
    for j, fp in enumerate(walk.footsteps[:-1]):
        frames = mid_stance_frames(walk, j)
        assert len(frames) >= 5
        ankle, pts = (g[frames] for g in geometry[fp["foot"]])
        target = np.array(fp["position"])
        heading = pts[:, 1] - ankle
        yaw = np.degrees(np.arctan2(heading[:, 0], heading[:, 2])) - fp["yaw_deg"]
        worst_yaw = max(worst_yaw, np.abs((yaw + 180.0) % 360.0 - 180.0).max())
        worst_h = max(worst_h, np.linalg.norm(ankle[:, [0, 2]] - target[[0, 2]], axis=-1).max())
        lowest = height_above(np.concatenate([ankle[:, None], pts], axis=1), target, planes[j]).min(axis=1)
        worst_v = max(worst_v, np.abs(lowest).max())
        worst_skate = max(worst_skate, np.linalg.norm(ankle - ankle[0], axis=-1).max())
    assert worst_h <= 0.01, f"{name}: ankle {worst_h * 100:.2f} cm off its footprint"
    assert worst_v <= 0.01, f"{name}: foot {worst_v * 100:.2f} cm off its footprint's height"
    assert worst_skate <= 0.005, f"{name}: standing ankle drifts {worst_skate * 1000:.1f} mm"
    assert worst_yaw <= 0.25, f"{name}: standing foot {worst_yaw:.2f}° off its footprint's heading"
    # the last footprint is reached at the closing heel strike: the heel rests where the flat foot's heel
    # will, and the ankle is behind the footprint by the roll still to come (the foot is toe-up)
    last = walk.footsteps[-1]
    ankle = geometry[last["foot"]][0][-1]
    foot_rot = walk.motion.global_transforms()[0][-1, library_legs(library)[last["foot"]].ankle]
    heel = ankle + quat.mul_vec(foot_rot, HEEL_POINT)
    flat_heel = np.array(last["position"]) + quat.mul_vec(quat.from_yaw(np.radians(last["yaw_deg"])), HEEL_POINT * [1, 0, 1])
    assert np.linalg.norm(heel[[0, 2]] - flat_heel[[0, 2]]) <= 0.01
    assert 0.01 <= np.linalg.norm(ankle[[0, 2]] - np.array(last["position"])[[0, 2]]) <= 0.04


# Footprints at uneven heights and headings: each step's blend starts as a mix with the step before's parameters,
# and the mix turned a standing foot by up to 3.8° on its footprint and back.
UNEVEN = [{"foot": "left", "position": [0.108, 0.0, 0.0], "yaw_deg": -1.4}, {"foot": "right", "position": [-0.04, -0.149, 0.593], "yaw_deg": 13.7},
          {"foot": "left", "position": [0.212, 0.123, 1.144], "yaw_deg": -0.6}, {"foot": "right", "position": [0.13, 0.183, 1.8], "yaw_deg": -3.6},
          {"foot": "left", "position": [0.384, -0.133, 2.266], "yaw_deg": -10.2}, {"foot": "right", "position": [0.17, 0.108, 3.051], "yaw_deg": -18.0},
          {"foot": "left", "position": [0.428, -0.043, 3.653], "yaw_deg": -27.0}, {"foot": "right", "position": [0.162, -0.061, 4.363], "yaw_deg": 7.5},
          {"foot": "left", "position": [0.504, 0.149, 5.054], "yaw_deg": -0.3}, {"foot": "right", "position": [0.37, 0.149, 5.745], "yaw_deg": 34.0}]


def test_the_yaw_metric_reads_a_foot_tilted_onto_a_cross_slope_by_its_heading_not_its_tilt(library):
    # Straight across a 35 % cross-slope: the standing feet, tilted onto it about the ankle, swing their toe joints
    # sideways while their soles keep the footprints' heading (heel to toe tip within 0.05 deg); read by the ankle to
    # toe joint as it was, that was 9.7 deg of yaw error.
    xs, zs = np.arange(-1.0, 1.01, 0.05), np.arange(-1.0, 6.01, 0.05)
    terrain = {"heightfield": {"origin": [-1.0, -1.0], "cell_m": 0.05, "heights": np.tile(0.35 * xs, (len(zs), 1)).round(5).tolist()}}
    steps = [{"foot": ("left", "right")[i % 2], "position": [(0.1, -0.1)[i % 2], None, 0.65 * i], "yaw_deg": 0.0} for i in range(8)]
    walk = synthesize_walk(library, steps, terrain=terrain)
    grot, gpos = walk.motion.global_transforms()
    legs = library_legs(library)
    for s in walk.steps:  # the soles' own heading, mid-step, of the standing foot
        leg, f = legs[other_foot(s["foot"])], (s["start_frame"] + s["end_frame"]) // 2
        sole = gpos[f, leg.toe] + quat.mul_vec(grot[f, leg.toe], leg.toe_tip) - gpos[f, leg.ankle] - quat.mul_vec(grot[f, leg.ankle], leg.heel_local)
        assert abs(np.degrees(np.arctan2(sole[0], sole[2]))) < 0.2
    assert walk.metrics["footprint_yaw_max_deg"] < 0.2


@pytest.mark.parametrize("fps", [30, 60, 240])
def test_a_flat_standing_foot_keeps_its_footprints_heading(library, fps):
    """While its heel and toe tip rest on the footprint (within 3 mm of its height), a standing foot's heading
    (ankle to toe joint) is its footprint's: it does not turn on the ground."""
    walk = synthesize_walk(library, UNEVEN, fps=fps)
    grot = walk.motion.global_transforms()[0]
    legs = library_legs(library)
    worst = 0.0
    for j, fp in enumerate(walk.footsteps[:-1]):
        step = next(s for s in walk.steps if s["footstep"] == j + 1)
        frames = np.arange(step["start_frame"], step["end_frame"] + 1)
        ankle, pts = (g[frames] for g in foot_geometry(walk.motion, library, fp["foot"]))
        heel = ankle + quat.mul_vec(grot[frames, legs[fp["foot"]].ankle], HEEL_POINT)
        flat = (np.abs(heel[:, 1] - fp["position"][1]) <= 0.003) & (np.abs(pts[:, -1, 1] - fp["position"][1]) <= 0.003)
        assert flat.sum() >= 0.3 * len(frames)
        heading = (pts[:, 1] - ankle)[flat]
        turn = np.degrees(np.arctan2(heading[:, 0], heading[:, 2])) - fp["yaw_deg"]
        worst = max(worst, np.abs((turn + 180.0) % 360.0 - 180.0).max())
    assert worst <= 0.4, f"a standing foot turns {worst:.2f}° off its footprint's heading"


@pytest.mark.parametrize("name", COURSES)
def test_heel_stays_put_while_the_foot_rolls_down(course_walks, library, name):
    # From heel strike to the flat foot the foot turns about its heel: the heel does not slide.
    walk = course_walks[name, True]
    grot = walk.motion.global_transforms()[0]
    legs = library_legs(library)
    worst = 0.0
    for j, fp in enumerate(walk.footsteps[:-1]):
        strike = next(s for s in walk.steps if s["footstep"] == j + 1)["start_frame"]  # the first frame from its heel strike on
        frames = np.arange(strike, mid_stance_frames(walk, j)[0] + 1)
        ankle = foot_geometry(walk.motion, library, fp["foot"])[0][frames]
        heel = ankle + quat.mul_vec(grot[frames, legs[fp["foot"]].ankle], HEEL_POINT)
        worst = max(worst, np.linalg.norm((heel - heel[0])[:, [0, 2]], axis=-1).max())
    assert worst <= 0.005, f"{name}: the heel slides {worst * 1000:.1f} mm as the foot rolls down"


@pytest.mark.parametrize("name", ["stairs", "stones"])
def test_stepping_down_lands_without_a_knee_snap(course_walks, library, name):
    # Coming down past a stair's nosing (or a stone's rim) the foot comes over the edge early instead of
    # being lifted over it and dropped; where the footprint is lower than the blend lands, the body comes down
    # instead of the landing knee snapping straight: that knee turns no faster than 1.15x the free blend's.
    locked, free = course_walks[name, True], course_walks[name, False]
    fs = locked.footsteps
    for step in locked.steps:
        if fs[step["footstep"]]["position"][1] >= fs[step["footstep"] - 1]["position"][1] - 0.05:
            continue
        knee = locked.motion.skeleton.index(library.rig[f"{step['foot']}_knee"])
        frames = np.arange(step["end_frame"] - 15, step["end_frame"] + 1)

        def fastest(walk):
            rot = walk.motion.rotations[:, knee]
            return (np.degrees(quat.angle_between(rot[frames + 1], rot[frames])) * walk.motion.fps).max()

        assert fastest(locked) <= max(1.15 * fastest(free), 400.0), (name, step["footstep"], fastest(locked), fastest(free))


def test_stepping_up_leaves_without_a_knee_snap(course_walks, library):
    # A foot leaving a stair with the next riser just ahead is held back until it has risen, instead of being
    # lifted over the riser at once; one leaving the last stair for the level top (17 cm below where a level
    # step takes off) starts as the climb before it continued. Either way the knee turns no faster than 1.5x
    # the free blend's in the first third of a second.
    locked, free = course_walks["stairs", True], course_walks["stairs", False]
    fs = [f["position"][1] for f in locked.footsteps]
    checked = off_steady = 0
    for step in locked.steps:
        j = step["footstep"]
        if j < 2 or fs[j] <= fs[j - 2] + 0.05:
            continue
        off_steady += abs(fs[j - 2] - (fs[j - 1] - step["params"]["rise_m"])) > 0.1
        knee = locked.motion.skeleton.index(library.rig[f"{step['foot']}_knee"])
        frames = np.arange(step["start_frame"], step["start_frame"] + 20)

        def fastest(walk):
            rot = walk.motion.rotations[:, knee]
            return (np.degrees(quat.angle_between(rot[frames + 1], rot[frames])) * walk.motion.fps).max()

        assert fastest(locked) <= max(1.5 * fastest(free), 400.0), (j, fastest(locked), fastest(free))
        checked += 1
    assert checked >= 5 and off_steady == 2  # the climb, step over step, and the steps onto the first stair and the top


def test_carry_over_grows_smoothly_with_the_change_of_parameters():
    # none for a walk's first step or a steady one, all from 2 cm (or 2 degrees) of change, smooth between, so
    # nudging a footprint never switches the transition on at once
    base = {"forward_m": 0.7, "lateral_m": 0.12, "rise_m": 0.0, "turn_deg": 0.0}
    rises = np.linspace(0.0, 0.03, 61)
    strength = carry_over_strength([{**base, "rise_m": r} for r in rises], [base] * len(rises))
    assert strength[rises <= 0.01].max() == 0.0 and strength[rises >= 0.02].min() == 1.0
    assert np.all(np.diff(strength) >= 0.0) and np.abs(np.diff(strength)).max() < 0.08
    turns = carry_over_strength([{**base, "turn_deg": 1.5}, {**base, "turn_deg": 3.0}, base], [base, base, None])
    np.testing.assert_allclose(turns, [0.5, 1.0, 0.0])


@pytest.mark.parametrize("turn", [-30.0, -40.0, -45.0])
def test_a_short_inward_turn_after_a_straight_step_flicks_no_toe(library, turn):
    # Its swing foot passes the stance foot 11 ms after toe-off (a straight step's: 200 ms later). Carried over
    # at the same generic time, the straight step's blend raced from toe-off to mid-swing in that time: the toe
    # turned 21-39 degrees in one frame (1,852 deg/s at 60 fps, 4,708 at 120), in the blend itself.
    steps = [{"foot": "left", "position": [0.1, 0.0, 0.0], "yaw_deg": 0.0},
             {"foot": "right", "position": [-0.02, 0.0, 0.7], "yaw_deg": 0.0},
             {"foot": "left", "position": [0.17, 0.0, 1.0], "yaw_deg": turn}]
    for fps in (60, 120):
        for locking in (False, True):
            walk = synthesize_walk(library, steps, fps=fps, foot_locking=locking)
            assert not walk.steps[-1]["clamped"]
            assert walk.motion.turn_speeds().max() < 900.0, (fps, locking)


def test_carry_over_needs_the_two_blends_to_keep_about_the_same_pace():
    # sampled at the same generic time, a double support one frame long would race the other blend through its own
    k = np.array([[0.0, 0.06, 0.24, 0.57]])
    for k1, expected in ((0.06, 1.0), (0.03, 1.0), (0.0225, 0.5), (0.015, 0.0), (0.0012, 0.0)):
        other = np.array([[0.0, k1, 0.24, 0.57]])
        np.testing.assert_allclose(pace_agreement(k, other), [expected], atol=1e-9)
        np.testing.assert_allclose(pace_agreement(other, k), [expected], atol=1e-9)


@pytest.mark.parametrize("name", COURSES)
def test_every_leg_reaches_its_targets(course_walks, name):
    # A trailing foot pushing off from below the step's own steady state (the top of the stairs, a stone
    # lower than the last) used to stretch its leg short of the footprint.
    assert course_walks[name, True].metrics["unreachable"] == []


@pytest.mark.parametrize("turn", [30.0, 45.0, 60.0])
def test_coming_to_a_halt_turning_in_slows_the_body_without_a_surge(library, turn):
    # 0.7 m steps, then two footprints side by side facing `turn` (the first closing step turns in, and is clamped
    # to the library's shortest, 0.3 m): that step's blend starts with the pelvis 0.3 m ahead of where the walk's
    # is, and its join offset, faded over 0.25 s, sped the body from 1.23 up to 2.02-2.32 m/s before it stopped
    a = np.radians(turn)
    side = 0.1 * np.array([np.cos(a), -np.sin(a)])  # half the feet's spacing toward the left foot, facing `turn`
    steps = [{"foot": "left", "position": [0.1, 0.0, 0.0], "yaw_deg": 0.0}, {"foot": "right", "position": [-0.1, 0.0, 0.7], "yaw_deg": 0.0},
             {"foot": "left", "position": [0.1, 0.0, 1.4], "yaw_deg": 0.0},
             {"foot": "right", "position": [-side[0], 0.0, 1.4 - side[1]], "yaw_deg": turn},
             {"foot": "left", "position": [side[0], 0.0, 1.4 + side[1]], "yaw_deg": turn}]
    for fps in (30, 60, 120):
        walk = synthesize_walk(library, steps, fps=fps)
        assert walk.steps[-2]["clamped"]
        speed = np.linalg.norm(np.diff(walk.motion.root_positions[:, [0, 2]], axis=0), axis=-1) * fps
        approach = float(np.median(speed[int(0.3 * fps):int(0.6 * fps)]))
        assert speed[int(0.6 * fps):].max() <= 1.1 * approach, (fps, approach, speed.max())


@pytest.mark.parametrize("rise, onto, then", [(0.25, 0.85, 0.3), (0.25, 0.85, 0.45), (0.3, 0.8, 0.3)])
def test_a_long_step_up_onto_a_box_then_a_short_one_raises_the_body_without_a_surge(library, rise, onto, then):
    # The short step carries over from the step up: at its pace the pose's share of the step up raised the pelvis
    # 0.35 m in 0.2 s, at up to 2.4-2.7 m/s (a joint at 598-688 deg/s); its height now goes its own way
    steps = [{"foot": "left", "position": [0.1, 0.0, 0.0], "yaw_deg": 0.0}, {"foot": "right", "position": [-0.1, 0.0, 0.65], "yaw_deg": 0.0},
             {"foot": "left", "position": [0.1, 0.0, 1.3], "yaw_deg": 0.0}]
    for foot, z in (("right", 1.3 + onto), ("left", 1.3 + onto + then), ("right", 1.3 + onto + then + 0.65)):
        steps.append({"foot": foot, "position": [0.1 if foot == "left" else -0.1, rise, z], "yaw_deg": 0.0})
    edge = 1.3 + onto - 0.15
    terrain = {"heightfield": {"origin": [-1.0, -1.0], "cell_m": 0.05,
                               "heights": [[rise if -1.0 + 0.05 * k >= edge else 0.0] * 41 for k in range(161)]}}
    for fps in (30, 60, 120):
        walk = synthesize_walk(library, steps, fps=fps, terrain=terrain)
        assert not any(s["clamped"] for s in walk.steps)
        rising = np.diff(walk.motion.root_positions[:, 1]) * fps
        assert rising.max() <= 1.5, (fps, rising.max())  # (1.2 m/s, 1.4 for the 0.3 m box)
        assert walk.metrics["terrain_penetration_max_m"] <= 1e-6


def test_a_step_beyond_any_leg_stretches_the_leg_instead_of_dropping_the_body_to_the_floor(library):
    # Two steps 1.3 m along between the feet and half a metre up each, the library's longest step 0.9 and highest
    # 0.3: the legs cannot reach them even with the body down all it may come (a 1.5 m step, allowed before, brought
    # the root down to 0.14 m; one 1.3 m step among others is reached once the body keeps its speed across the joins
    # and the step after it leaves from where its trailing foot stands)
    steps = straight(5, step=0.7)
    for i, later in enumerate(steps[3:]):
        later["position"][1] += 0.5 * (i + 1)
        later["position"][2] += 0.6 * (i + 1)
    walk = synthesize_walk(library, steps)
    free = synthesize_walk(library, steps, foot_locking=False)
    leg = library_legs(library)["left"]
    length = float(np.linalg.norm(library.skeleton.offsets[leg.knee]) + np.linalg.norm(library.skeleton.offsets[leg.ankle]))
    assert walk.steps[2]["clamped"]
    assert walk.motion.root_positions[:, 1].min() >= free.motion.root_positions[:, 1].min() - MAX_DROP_OF_LEG * length - 0.02
    assert any(u["step"] == 4 for u in walk.metrics["unreachable"])  # stretched as far as it goes, and reported


@pytest.mark.parametrize("tread, riser, count, down", [(0.30, 0.17, 2, False), (0.314, 0.149, 4, False),
                                                       (0.32, 0.25, 2, False), (0.28, 0.22, 4, False),
                                                       (0.30, 0.17, 3, True), (0.24, 0.17, 4, False),
                                                       (0.20, 0.17, 4, False), (0.24, 0.12, 4, False)])
def test_stairs_whose_treads_hold_the_foot_only_just_give_no_knee_snap(library, tread, riser, count, down):
    # Footprints in the middle of 0.30 m treads put the toe tip in the next riser while the foot stands. Lifting
    # the foot out of it as the heel came up (or as it came down onto such a footprint) snapped the knee in a
    # frame: 1,700-3,000 deg/s. Lifted out of it at toe-off, a riser's height in four frames, 870-1,090 deg/s
    # climbing; the foot now draws its toes back out of the riser as its heel rises. On 0.20-0.24 m treads
    # 8 cm of that was not enough: the foot was still lifted 12-17 cm as it rolled off, at 820-970 deg/s.
    steps, terrain = stairs_course(tread, riser, count, down)
    locked = synthesize_walk(library, steps, terrain=terrain)
    assert locked.motion.turn_speeds().max() < 750.0
    # coming down onto such a footprint, the lift lets go as the landing begins, not in its last frames: at
    # 120 fps the last tenth of a second of every step (it was up to 1,290 deg/s)
    fast = synthesize_walk(library, steps, terrain=terrain, fps=120)
    speed = fast.motion.turn_speeds().max(axis=1)
    assert max(speed[s["end_frame"] - 12:s["end_frame"]].max() for s in fast.steps) < 900.0
    assert locked.metrics["swing_terrain_penetration_max_m"] <= 0.005
    assert locked.metrics["footprint_horizontal_max_m"] <= 0.01 and locked.metrics["unreachable"] == []


@pytest.mark.parametrize("params", [(0.32, 0.29, 0.24, -29.0), (0.30, 0.25, 0.25, -30.0), (0.35, 0.30, 0.30, -40.0)])
def test_a_foot_leaving_a_steep_turning_climb_rises_without_a_knee_snap(params):
    # Steps rising 0.24-0.30 m over 0.30-0.35 m while turning in (the generator's own steps, so no interpolation
    # error), planted on their footprints' levels: the landing's level reaches close to where the swing foot
    # takes off. Lifted only as the terrain came under it, the foot rose up to 24 cm in four frames after toe-off
    # and the knee turned at 830-1,000 deg/s; the lift now rises ahead of the need, at most 0.5 m/s (380 deg/s).
    from engine.steps import planted_step
    from walk_support import ProceduralSteps

    names = ("forward_m", "lateral_m", "rise_m", "turn_deg")
    motion, _, _ = planted_step(ProceduralSteps(60.0), dict(zip(names, params)), "left", 60.0)
    assert motion.turn_speeds().max() < 500.0


@pytest.mark.parametrize("riser, behind", [(0.17, 0.07), (0.20, 0.07), (0.17, 0.16), (0.20, 0.12)])
def test_going_down_stairs_the_heel_clears_the_nosing_it_steps_past(library, riser, behind):
    # A footprint `behind` m past the nosing it steps down from: the back of the heel is 5 cm behind the ankle,
    # so it passes the nosing close. The lift checked the sole below the ankle, the ball and the toe tip only:
    # the heel went 14-45 mm through the nosing at 30-120 fps. Measured here along the whole sole, 1 cm apart.
    from engine.terrain import Terrain
    from engine.feet import HEEL_BEHIND

    tread = 0.32
    steps, terrain = stairs_course(tread, riser, 4, down=True, on=tread - behind)
    ground, legs = Terrain.from_spec(terrain), library_legs(library)
    for fps in (30, 60, 120):
        walk = synthesize_walk(library, steps, terrain=terrain, fps=fps)
        grot, gpos = walk.motion.global_transforms()
        worst = 0.0
        for s in walk.steps:
            leg = legs[s["foot"]]
            heel = leg.heel_local - HEEL_BEHIND * (leg.ball_local - leg.heel_local) * [1.0, 0.0, 1.0]
            sole = heel + np.linspace(0.0, 1.0, 19)[:, None] * (leg.ball_local - heel)
            a, b = s["start_frame"], s["end_frame"]
            frames = np.arange(a + int(0.25 * (b - a)), a + int(0.9 * (b - a)))
            pts = gpos[frames, None, leg.ankle] + quat.mul_vec(grot[frames, None, leg.ankle], sole)
            worst = max(worst, float((ground.height_at(pts) - pts[..., 1]).max()))
        assert worst <= 0.0025, f"{fps} fps: the sole {worst * 1000:.1f} mm into a stair"
        assert walk.motion.turn_speeds().max() < 900.0
        assert walk.metrics["footprint_horizontal_max_m"] <= 0.01 and walk.metrics["footprint_vertical_max_m"] <= 0.01


@pytest.mark.parametrize("ground", ["stair", "slope"])
def test_a_walk_that_starts_by_stepping_up_starts_on_the_ground(library, ground):
    # The first step's swing foot starts where its blend's steady state has it: one rise below the first
    # footprint, 17 cm in the ground for a stair, with the hips 17 cm low. It now starts from its level twin.
    from engine.footlock import foot_points
    from engine.terrain import Terrain

    zs, xs = np.arange(-1.0, 3.0, 0.02), np.arange(-0.6, 0.6, 0.02)
    rise = np.where(zs >= 0.45, 0.17, 0.0) if ground == "stair" else np.clip(zs - 0.3, 0.0, None) * np.tan(np.radians(20.0))
    terrain = {"heightfield": {"origin": [-0.6, -1.0], "cell_m": 0.02, "heights": np.repeat(rise[:, None], len(xs), 1).tolist()}}
    steps = [{"foot": "left" if i % 2 == 0 else "right", "position": [0.1 if i % 2 == 0 else -0.1, None, 0.7 * i], "yaw_deg": 0.0}
             for i in range(3)]
    walk = synthesize_walk(library, steps, terrain=terrain)
    level = synthesize_walk(library, [{**s, "position": [s["position"][0], 0.0, s["position"][2]]} for s in steps])
    assert walk.motion.root_positions[0, 1] >= level.motion.root_positions[0, 1] - 0.03
    ground_at = Terrain.from_spec(terrain)
    legs = library_legs(library)
    for leg in legs.values():
        ankle, rotation, points = foot_points(library.skeleton, leg, walk.motion.root_positions[:12], walk.motion.rotations[:12])
        sole = np.concatenate([points, (ankle + quat.mul_vec(rotation, leg.ball_local))[:, None]], axis=1)
        assert (ground_at.height_at(sole) - sole[..., 1]).max() <= 0.002, leg.foot


@pytest.mark.parametrize("grade", [0.10, 0.25])
def test_a_walk_that_starts_downhill_starts_with_its_trailing_foot_out_of_the_slope(library, grade):
    # The first step's trailing foot stands on no footprint: its blend starts it one step behind, where a slope
    # down is higher. The depth it stood in was left to it until toe-off, as on a footprint: 52 mm into a 10 %
    # slope, 132 mm into a 25 % one, for the first 9 frames.
    from engine.terrain import Terrain
    from engine.feet import sole_points

    zs, xs = np.arange(-1.5, 5.52, 0.02), np.arange(-1.0, 1.02, 0.02)
    heights = -grade * np.repeat(zs[:, None], len(xs), axis=1)
    terrain = {"heightfield": {"origin": [-1.0, -1.5], "cell_m": 0.02, "heights": heights.tolist()}}
    steps = [{"foot": "left" if i % 2 == 0 else "right", "position": [0.1 if i % 2 == 0 else -0.1, None, 0.65 * i],
              "yaw_deg": 0.0} for i in range(6)]
    ground, legs = Terrain.from_spec(terrain), library_legs(library)
    for fps in (60, 120):
        walk = synthesize_walk(library, steps, fps=fps, terrain=terrain)
        grot, gpos = walk.motion.global_transforms()
        for leg in legs.values():
            sole = gpos[:, None, leg.ankle] + sole_points(leg, library.skeleton, grot[:, leg.ankle], walk.motion.rotations[:, leg.toe])
            depth = float((ground.height_at(sole) - sole[..., 1]).max())
            assert depth <= 0.001, f"{fps} fps: the {leg.foot} foot {depth * 1000:.1f} mm into the slope"
        assert walk.metrics["terrain_penetration_max_m"] <= 0.001
        assert walk.motion.turn_speeds().max() < 600.0


@pytest.mark.parametrize("course, soles, shins", [(lambda: crossing_over(0.06), 0.09, 0.10), (lambda: turning_back(2), 0.06, 0.09)],
                         ids=["crossing over", "turning back"])
def test_a_swing_foot_passes_clear_of_the_standing_foot_and_shin(library, course, soles, shins):
    # Crossing over, and turning back on the spot, the swing foot's sole passed 6.3-6.7 cm (4.7) from the standing
    # foot's and the shins 7.7 cm (4.5-5.0) apart, measured as lines while the foot is 4 cm or more in the air.
    legs = library_legs(library)
    for fps in (60, 240):
        walk = synthesize_walk(library, course(), fps=fps)
        feet, legs_apart = swing_gaps(walk, legs)
        assert feet >= soles and legs_apart >= shins, (fps, feet, legs_apart)
        assert walk.motion.turn_speeds().max() < 700.0


@pytest.mark.parametrize("by, sway", [(0.0, 0.045), (0.06, 0.045), (0.1, 0.045), (-0.25, 0.09)])
def test_footprints_narrower_or_wider_than_the_library_keep_the_pelvis_between_the_feet(library, by, sway):
    # The library's steps are 5-35 cm wide. Blended at the nearest width and placed on each standing foot, the pelvis
    # went over that foot: 5.4, 17.3 and 25.3 cm from side to side with the footprints in line, and 6 or 10 cm past
    # it; 23.1 cm with them 0.5 m apart (as between the narrowest and the widest steps now: 3.2 and 8.1 cm).
    for fps in (60, 240):
        steps = crossing_over(by)
        walk = synthesize_walk(library, steps, fps=fps)
        frames = slice(walk.steps[2]["start_frame"], walk.steps[-2]["end_frame"])
        assert pelvis_sway(walk) < sway, f"{fps} fps: the pelvis sways {100 * pelvis_sway(walk):.1f} cm"
        if by < 0.0:  # wider apart: the swing foot goes across with the body (it swung 15 cm inside its line)
            ankles = global_positions(walk.motion)[frames][:, [library.skeleton.index(library.rig[f"{f}_ankle"]) for f in ("left", "right")], 0]
            assert np.abs(ankles - [steps[0]["position"][0], steps[1]["position"][0]]).max() < 0.02
        assert walk.motion.turn_speeds().max() < 600.0
        assert walk.metrics["footprint_horizontal_max_m"] <= 0.001 and walk.metrics["foot_skate_max_m"] <= 0.005


@pytest.mark.parametrize("side", ["take-off", "landing"])
def test_stepping_over_a_wall_by_a_footprint_lifts_and_lowers_the_foot_without_a_pop(library, side):
    # A 30 cm wall 5 cm past the toes of the foot leaving, or behind the heel of the foot landing: the lift rose
    # when due (or came down as the landing faded in) within a few frames, and the knee turned at 1,128-1,258
    # deg/s (1,188-1,441 landing) at 60-240 fps.
    steps, terrain = wall_course(0.30, 0.05, side)
    for fps in (60, 240):
        walk = synthesize_walk(library, steps, fps=fps, terrain=terrain)
        fastest = float(walk.motion.turn_speeds().max())
        assert fastest < 950.0, f"{fps} fps: a joint turned at {fastest:.0f} deg/s"
        m = walk.metrics  # (a standing toe tip reaches the wall's foot: the footprint's own, as on stairs)
        assert m["swing_terrain_penetration_max_m"] <= 0.001, f"{fps} fps: a swing sole in the wall"
        assert m["footprint_vertical_max_m"] <= 0.001 and m["footprint_horizontal_max_m"] <= 0.001


@pytest.mark.parametrize("grade", [0.2, 0.3])
def test_a_foot_at_the_foot_of_a_slope_rests_on_heel_and_toe_not_toes_in_the_slope(library, grade):
    # Level ground, then a rise starting right under the ankle of footprint 3: the ground under that sole is no
    # plane, so the foot stood level and its toes went 41 mm into a 20 % slope (61 mm into a 30 % one).
    from engine.terrain import Terrain
    from engine.feet import sole_points

    zs = np.arange(-1.0, 6.01, 0.02)
    heights = grade * np.maximum(zs - 1.8, 0.0)[:, None].repeat(51, axis=1)
    terrain = {"heightfield": {"origin": [-0.5, -1.0], "cell_m": 0.02, "heights": heights.tolist()}}
    steps = [{"foot": "left" if i % 2 == 0 else "right", "position": [0.1 if i % 2 == 0 else -0.1, None, 0.6 * i],
              "yaw_deg": 0.0} for i in range(8)]
    ground, legs = Terrain.from_spec(terrain), library_legs(library)
    walk = synthesize_walk(library, steps, fps=60, terrain=terrain)
    grot, gpos = walk.motion.global_transforms()
    depth = 0.0
    for leg in legs.values():
        sole = gpos[:, None, leg.ankle] + sole_points(leg, library.skeleton, grot[:, leg.ankle], walk.motion.rotations[:, leg.toe])
        depth = max(depth, float((ground.height_at(sole) - sole[..., 1]).max()))
    assert depth <= 0.005, f"a sole {depth * 1000:.1f} mm into the terrain"
    assert walk.metrics["footprint_vertical_max_m"] <= 0.001 and walk.metrics["footprint_horizontal_max_m"] <= 0.001


@pytest.mark.parametrize("fps", [30, 60])
def test_a_foot_standing_across_a_valley_spans_it_from_heel_to_toe(library, fps):
    """22 % slopes meeting under footprint 4's sole: it stood level at the crease, its toe tip 22.7 mm into the far
    slope. Its sole now rests on the line from heel to toe (the toe tip, beyond that line's end, 6.9 mm in)."""
    from engine.feet import sole_points
    from engine.terrain import Terrain

    steps = [{"foot": "left", "position": [0.085, None, 0.0], "yaw_deg": 0.0}, {"foot": "right", "position": [-0.093, None, 0.633], "yaw_deg": 2.5},
             {"foot": "left", "position": [0.204, None, 1.125], "yaw_deg": 8.5}, {"foot": "right", "position": [0.055, None, 1.839], "yaw_deg": 2.9},
             {"foot": "left", "position": [0.202, None, 2.45], "yaw_deg": -4.7}, {"foot": "right", "position": [-0.069, None, 2.967], "yaw_deg": -5.6},
             {"foot": "left", "position": [0.062, None, 3.46], "yaw_deg": -6.9}, {"foot": "right", "position": [-0.203, None, 3.974], "yaw_deg": -11.2}]
    zs, xs = np.arange(-1.0, 5.0, 0.02), np.arange(-1.0, 1.0, 0.02)
    spec = {"heightfield": {"origin": [-1.0, -1.0], "cell_m": 0.02,
                            "heights": ((0.223 * np.abs(zs - 2.5))[:, None] * np.ones((1, len(xs)))).tolist()}}
    walk, terrain = synthesize_walk(library, steps, fps=fps, terrain=spec), Terrain.from_spec(spec)
    grot, gpos = walk.motion.global_transforms()
    deepest = 0.0
    for leg in library_legs(library).values():
        pts = gpos[:, leg.ankle][:, None] + sole_points(leg, walk.motion.skeleton, grot[:, leg.ankle], walk.motion.rotations[:, leg.toe])
        depth = terrain.height(pts[..., 0].ravel(), pts[..., 2].ravel()).reshape(pts.shape[:2]) - pts[..., 1]
        deepest = max(deepest, float(depth.max()))
    assert deepest <= 0.008, f"a sole point {1000 * deepest:.1f} mm into the ground"
    assert walk.metrics["footprint_vertical_max_m"] <= 0.001 and walk.motion.turn_speeds().max() < 600.0


@pytest.mark.parametrize("fps", [120, 240])
def test_the_body_keeps_its_speed_across_a_join(library, fps):
    """A 24 cm step up (0.95 s) into level 0.5 m steps (0.54 s): offset smoothing joined the pelvis's places but not
    its speeds, and it went from 0.74 to 1.31 m/s forward in a frame (the carried-over blend runs at the faster
    step's pace). The velocity is now carried over too: across a join it changes no faster than inside a step."""
    prints = [(0.1, 0.0, 0.0), (-0.1, 0.0, 0.7), (0.1, 0.24, 1.4), (-0.1, 0.24, 1.9), (0.1, 0.24, 2.4), (-0.1, 0.24, 2.9)]
    steps = [{"foot": ("left", "right")[i % 2], "position": list(p), "yaw_deg": 0.0} for i, p in enumerate(prints)]
    walk = synthesize_walk(library, steps, fps=fps)
    velocity = np.diff(walk.motion.root_positions[:-1], axis=0) * fps  # (the closing frame is held, not moved to)
    change = np.linalg.norm(np.diff(velocity, axis=0), axis=-1)  # [i]: from frames i, i+1 to frames i+1, i+2
    across = np.zeros(len(change), bool)
    for step in walk.steps[1:]:
        across[step["start_frame"] - 2:step["start_frame"]] = True
    assert change[across].max() <= change[~across].max(), (change[across].max(), change[~across].max())
    assert walk.motion.turn_speeds().max() < 650.0  # 726 and 746 deg/s before
    assert walk.metrics["footprint_horizontal_max_m"] <= 1e-4 and walk.metrics["foot_skate_max_m"] <= 0.005


def test_carrying_the_speed_over_adds_no_jolt_at_low_frame_rates(library, monkeypatch):
    """Round a 90 degree corner in four footsteps at 30 fps: the steps' first and last speeds measured by chords to
    their second frames lagged by half a chord, and the carry-over of the difference sped the pelvis up by 0.33-0.35
    m/s in a frame (0.22-0.25 without it). Taken from a parabola there, it adds nothing."""
    prints = [(0.1, 0.0, 0), (-0.1, 0.7, 0), (0.1, 1.4, 0), (-0.1, 2.1, 0), (0.1, 2.8, 0), (-0.2, 3.301, -22.5), (-0.342, 3.867, -45),
              (-0.908, 4.01, -67.5), (-1.41, 4.31, -90), (-2.11, 4.11, -90), (-2.81, 4.31, -90), (-3.51, 4.11, -90), (-4.21, 4.31, -90)]
    steps = [{"foot": ("left", "right")[i % 2], "position": [x, 0.0, z], "yaw_deg": float(yaw)} for i, (x, z, yaw) in enumerate(prints)]

    def largest_change():  # of the pelvis's velocity in a frame, m/s
        velocity = np.diff(synthesize_walk(library, steps, fps=30).motion.root_positions[:-1], axis=0) * 30
        return np.linalg.norm(np.diff(velocity, axis=0), axis=-1).max()

    carried = largest_change()
    monkeypatch.setattr(walk_module, "velocity_ease", lambda s, window: np.zeros_like(s))
    assert carried <= largest_change() + 0.01 and carried < 0.3


@pytest.mark.parametrize("fps", [60, 120])
def test_the_closing_heel_strike_keeps_the_body_as_low_as_the_frame_before(library, fps):
    """The closing frame is smoothed on its own (as a live walk makes it, once its end is known). Up a 5 % slope on an
    S-curve the legs' reach had held the body 8.6 mm down until then; the closing frame saw only its own 2.7 mm, so
    the body rose 6 mm in one frame and the standing knee snapped straight (697 deg/s at 120 fps, 186 the frame
    before). It now stays as low as the frame before it, as the first frame of a next step would."""
    prints = [(0.1, 0.0, 0), (-0.1, 0.65, 0), (0.1, 1.3, 0), (0.019, 1.974, 20), (0.514, 2.439, 40), (0.886, 3.007, 60),
              (1.51, 3.274, 40), (1.665, 3.936, 20), (1.972, 4.542, 0), (1.665, 5.148, -20), (1.51, 5.809, -40),
              (0.886, 6.076, -60), (0.514, 6.645, -40), (0.019, 7.109, -20), (0.1, 7.783, 0)]
    steps = [{"foot": ("left", "right")[i % 2], "position": [x, None, z], "yaw_deg": float(yaw)} for i, (x, z, yaw) in enumerate(prints)]
    zs, xs = np.arange(-1.0, 9.0, 0.05), np.arange(-1.0, 3.0, 0.05)
    spec = {"heightfield": {"origin": [-1.0, -1.0], "cell_m": 0.05,
                            "heights": ((0.05 * np.clip(zs - 0.5, 0.0, None))[:, None] * np.ones((1, len(xs)))).tolist()}}
    walk = synthesize_walk(library, steps, fps=fps, terrain=spec)
    speeds, root_y = walk.motion.turn_speeds().max(axis=1), walk.motion.root_positions[:, 1]
    assert abs(root_y[-1] - root_y[-2]) <= 0.001, f"the body moved {1000 * (root_y[-1] - root_y[-2]):+.1f} mm in the last frame"
    assert speeds[-1] <= speeds[-6:-1].max(), f"the closing frame turns a joint at {speeds[-1]:.0f} deg/s"
    assert walk.metrics["footprint_horizontal_max_m"] <= 1e-4  # the last footprint too, reached in that frame
    live = iter_walk(library, iter(steps), fps=fps, terrain=spec).walk()  # its closing frame made on its own
    np.testing.assert_allclose(live.motion.root_positions, walk.motion.root_positions, atol=1e-9)
    np.testing.assert_allclose(live.motion.rotations, walk.motion.rotations, atol=1e-9)


def test_standing_feet_lie_on_the_slope_and_level_feet_stay_level(course_walks, library):
    course = load_course("slope")
    planes = footprint_planes(course)
    # the ramp's footprints stand on its 8 % grade; the treads and stones are level (edges are no plane)
    assert max(abs(p[1]) for p in planes) == pytest.approx(0.08, abs=1e-9)
    assert all(np.all(p == 0.0) for name in ("stairs", "stones") for p in footprint_planes(load_course(name)))
    above = sole_ends_above_planes(course_walks["slope", True], library, planes)
    assert len(above) >= 8
    worst_below = max(-a.min() for a in above.values())  # heel or toe tip into the slope
    worst_lift = max(a.max() for a in above.values())  # the other end off it: the foot is not tilted
    assert worst_below <= 0.002, f"a standing foot {worst_below * 1000:.1f} mm into the slope"
    assert worst_lift <= 0.004, f"a standing foot {worst_lift * 1000:.1f} mm off the slope at heel or toe"


@pytest.mark.parametrize("name", ["curve", "zigzag"])
def test_on_a_turning_walk_the_head_turns_on_without_stopping(course_walks, library, name):
    # Each step's chest and head heading ran halfway between its footprints: on a curve they turned in a burst
    # after every join (at 2.7x the path's rate) and stood still for the rest of the step, 41-44 % of the frames.
    walk = course_walks[name, True]
    head = walk.motion.global_transforms()[0][:, library.skeleton.index("Head")]
    ahead = quat.mul_vec(head, np.array([0.0, 0.0, 1.0]))
    rate = np.degrees(np.diff(np.unwrap(np.arctan2(ahead[:, 0], ahead[:, 2])))) * walk.motion.fps
    prints = np.array([f["yaw_deg"] for f in walk.footsteps])
    turning = [s for s in walk.steps[2:-2] if abs(prints[s["footstep"]] - prints[s["footstep"] - 1]) >= 10.0]
    frames = np.concatenate([np.arange(s["start_frame"], s["end_frame"] + 1) for s in turning])
    assert len(turning) >= 4
    still = np.mean(np.abs(rate[frames]) < 2.0)
    assert still <= 0.1, f"the head stood still in {100 * still:.0f} % of the turning steps' frames"


def _fastest_at_and_between_joins(walk) -> tuple[float, float]:
    """The fastest joint turn over the frame pairs around the steps' joins, and over all the others (deg/s)."""
    speed = walk.motion.turn_speeds().max(axis=1)
    near = np.zeros(len(speed), bool)
    for s in walk.steps[1:]:
        near[s["start_frame"] - 2: s["start_frame"] + 1] = True
    return speed[near].max(), speed[~near].max()


@pytest.mark.parametrize("name", COURSES)
def test_course_joins_are_no_faster_than_inside_steps(course_walks, name):
    for locking in (True, False):
        walk = course_walks[name, locking]
        at, between = _fastest_at_and_between_joins(walk)
        ratio = at / between
        if locking:
            assert ratio <= 1.5, f"{name}: joins {ratio:.2f}x the fastest inside a step"
        assert walk.metrics["join_to_inside_ratio"] == pytest.approx(ratio, rel=1e-6)


@pytest.mark.parametrize("name", COURSES)
def test_course_joins_at_120_fps_are_no_faster_than_inside_steps(library, name):
    # A step ends at a heel strike: where the generator's ankle stopped dead on contact, the knee's speed jumped
    # there, and at 120 fps the stones' joins turned a joint 1.12x faster than anything inside their steps.
    course = load_course(name)
    at, between = _fastest_at_and_between_joins(synthesize_walk(library, course["footsteps"], fps=120, terrain=course.get("terrain")))
    assert at <= between, f"{name}: joins {at / between:.2f}x the fastest inside a step"


@pytest.mark.parametrize("gap", [0.0, 0.05, 0.4])
def test_a_walk_starting_against_a_wall_starts_its_trailing_foot_on_the_floor(library, gap):
    # The first step's trailing foot stands on no footprint: where its blend starts it, 0.65 m behind, it was lifted
    # onto whatever stood there. In front of a 0.8 m wall it stood on top of it and came down at 3,300-5,100 deg/s.
    cell = 0.02
    zs = np.arange(-2.0, 6.0, cell)
    heights = np.where(zs < -0.06 - gap, 0.8, 0.0)[:, None].repeat(61, axis=1)  # from `gap` behind the first heel
    terrain = {"heightfield": {"origin": [-0.6, -2.0], "cell_m": cell, "heights": heights.tolist()}}
    steps = [{"foot": ("left", "right")[i % 2], "position": [(0.1, -0.1)[i % 2], None, 0.65 * i], "yaw_deg": 0.0}
             for i in range(6)]
    walk = synthesize_walk(library, steps, terrain=terrain)
    ankle = global_positions(walk.motion)[0, library_legs(library)["right"].ankle]
    assert ankle[1] < 0.2 and walk.motion.turn_speeds().max() < 700.0, (ankle, walk.motion.turn_speeds().max())
    assert walk.metrics["swing_terrain_penetration_max_m"] <= 0.01 and walk.metrics["footprint_horizontal_max_m"] <= 1e-4


@pytest.mark.parametrize("name", [n for n in COURSES if "terrain" in load_course(n)])
def test_course_swing_foot_stays_above_the_terrain(course_walks, library, name):
    from engine.terrain import Terrain

    terrain = Terrain.from_spec(load_course(name)["terrain"])
    walk = course_walks[name, True]
    worst = 0.0
    for s in walk.steps:
        a, b = s["start_frame"], s["end_frame"]
        frames = np.arange(a + int(0.45 * (b - a)), a + int(0.8 * (b - a)))  # mid-swing, well clear of contacts
        _, pts = foot_geometry(walk.motion, library, s["foot"])
        worst = max(worst, (terrain.height_at(pts[frames]) - pts[frames][..., 1]).max())
    assert worst <= 0.002, f"{name}: swing foot {worst * 1000:.1f} mm into the ground"


@pytest.mark.parametrize("name", [n for n in COURSES if "terrain" in load_course(n)])
def test_course_swing_sole_clears_the_edges_from_toe_off_to_landing(course_walks, library, name):
    # The ball of the foot (the sole under the toe joint, 1.5 cm below it) went 11.5 mm into a stair's edge
    # going down: the lift looked at the toe joint. Then the back of the heel went 20 mm into the top landing's
    # nosing on the first step down: the lift looked at the sole below the ankle. Here the whole sole, from the
    # back of the heel to the ball, every centimetre.
    from engine.terrain import Terrain
    from engine.feet import HEEL_BEHIND

    terrain = Terrain.from_spec(load_course(name)["terrain"])
    walk = course_walks[name, True]
    legs = library_legs(library)
    grot, gpos = walk.motion.global_transforms()
    worst = (0.0, None)
    for s in walk.steps:
        leg = legs[s["foot"]]
        heel = leg.heel_local - HEEL_BEHIND * (leg.ball_local - leg.heel_local) * [1.0, 0.0, 1.0]
        sole = heel + np.linspace(0.0, 1.0, 19)[:, None] * (leg.ball_local - heel)  # 1 cm apart
        a, b = s["start_frame"], s["end_frame"]
        frames = np.arange(a + int(0.25 * (b - a)), a + int(0.9 * (b - a)))
        pts = gpos[frames, None, leg.ankle] + quat.mul_vec(grot[frames, None, leg.ankle], sole)
        depth = float((terrain.height_at(pts) - pts[..., 1]).max())
        worst = max(worst, (depth, s["footstep"]), key=lambda w: w[0])
    assert worst[0] <= 0.002, f"{name}: the sole of a swing foot {worst[0] * 1000:.1f} mm into the ground (footstep {worst[1]})"
    assert walk.metrics["swing_terrain_penetration_max_m"] <= 0.002


@pytest.mark.parametrize("name", COURSES)
def test_the_sole_clears_the_ground_in_mid_swing(course_walks, library, name):
    # People clear the ground by 1-2 cm at the toe. Without a terrain, the floor under a swing foot held it at no
    # height: on the curve and the zigzag (with locking) the toe tip slid along the floor for 26-40 cm of the
    # swing, 0.0 mm over it (the free blend: 1.3-2.8 mm); then 5 mm. Over the stairs, the stones and the slope the
    # sole was 5.0 mm over the terrain. From 0.4 of the step (the clearance grows in over the tenth of a second
    # after toe-off, which is at about 0.2) to 0.7.
    from engine.feet import sole_points
    from engine.terrain import Terrain
    walk, legs = course_walks[name, True], library_legs(library)
    spec = load_course(name).get("terrain")
    level = walk.footsteps[0]["position"][1]
    ground = Terrain.from_spec(spec).height_at if spec else (lambda pts: np.full(pts.shape[:-1], level))
    grot, gpos = walk.motion.global_transforms()
    lowest = np.inf
    for s in walk.steps:
        if s["footstep"] < 2:  # the first step's foot comes from no footprint
            continue
        leg = legs[s["foot"]]
        a, b = s["start_frame"], s["end_frame"]
        frames = np.arange(a + int(0.4 * (b - a)), a + int(0.7 * (b - a)))
        pts = gpos[frames, None, leg.ankle] + sole_points(leg, walk.motion.skeleton, grot[frames, leg.ankle],
                                                          walk.motion.rotations[frames, leg.toe])
        lowest = min(lowest, float((pts[..., 1] - ground(pts)).min()))
    assert lowest >= 0.0115, f"{name}: the sole {lowest * 1000:.1f} mm over the ground in mid-swing"


@pytest.mark.parametrize("kind", ["one 1.2 m step", "backwards"])
def test_without_a_terrain_a_free_swinging_foot_stays_above_the_floor(library, kind):
    # In the flight neither lock holds the foot; a step far beyond the library's (the body comes far down for it)
    # took it 80 mm into the floor there, a backward walk (clamped to forward steps) 9-13 mm. Measured along the
    # whole sole (the back of the heel to the ball, 1 cm apart) and the toe tip, in every frame.
    from engine.feet import HEEL_BEHIND

    if kind == "backwards":
        xz = [(0.1 if i % 2 == 0 else -0.1, -0.3 * i) for i in range(8)]
    else:
        xz = [(0.0, 0.0), (-0.2, 0.7), (0.0, 1.4), (-0.2, 2.1), (0.0, 3.3), (-0.2, 4.0), (0.0, 4.7), (-0.2, 5.4)]
    steps = [{"foot": "left" if i % 2 == 0 else "right", "position": [x, 0.0, z], "yaw_deg": 0.0} for i, (x, z) in enumerate(xz)]
    legs = library_legs(library)
    for fps in (60, 120):
        walk = synthesize_walk(library, steps, fps=fps)
        grot, gpos = walk.motion.global_transforms()
        for leg in legs.values():
            heel = leg.heel_local - HEEL_BEHIND * (leg.ball_local - leg.heel_local) * [1.0, 0.0, 1.0]
            sole = heel + np.linspace(0.0, 1.0, 19)[:, None] * (leg.ball_local - heel)
            pts = gpos[:, None, leg.ankle] + quat.mul_vec(grot[:, None, leg.ankle], sole)
            tip = gpos[:, leg.toe] + quat.mul_vec(grot[:, leg.toe], leg.toe_tip)
            depth = -min(pts[..., 1].min(), tip[:, 1].min())
            assert depth <= 0.001, f"{fps} fps: the {leg.foot} foot {depth * 1000:.1f} mm into the floor"
        assert walk.metrics["footprint_horizontal_max_m"] <= 0.01 and walk.metrics["footprint_vertical_max_m"] <= 0.01


@pytest.mark.parametrize("name", [n for n in COURSES if "terrain" not in load_course(n)])
def test_without_a_terrain_a_swing_foot_stays_above_the_level_it_walks_on(course_walks, library, name):
    # Just after toe-off the lock lets go of the foot, and the body coming down for the other leg's reach took
    # it 6.6 mm into the floor of a level walk (the blend itself: 2.4 mm).
    from engine.footlock import foot_points

    walk = course_walks[name, True]
    motion, legs = walk.motion, library_legs(library)
    level = walk.footsteps[0]["position"][1]
    assert all(f["position"][1] == level for f in walk.footsteps)
    worst = 0.0
    for s in walk.steps:
        leg = legs[s["foot"]]
        a, b = s["start_frame"], s["end_frame"]
        frames = np.arange(a + int(0.25 * (b - a)), a + int(0.9 * (b - a)))
        ankle, rotation, points = foot_points(motion.skeleton, leg, motion.root_positions[frames], motion.rotations[frames])
        ball = ankle + quat.mul_vec(rotation, leg.ball_local)  # with the heel, toe joint and toe tip
        worst = max(worst, float(level - min(points[..., 1].min(), ball[:, 1].min())))
    assert worst <= 0.001, f"{name}: a swing foot {worst * 1000:.1f} mm into the floor"


@pytest.mark.parametrize("name", COURSES)
def test_a_rolling_off_foot_does_not_slide_on_the_ground(course_walks, library, name):
    # As the heel rises the foot turns about its toe joint, then its toe tip, and neither slides. The blend's own
    # roll-off slid the toe tip along the ground by 21 mm on the curve (median of the steps; 26 mm at most),
    # 79 mm on the stones and the ball 13 mm on the stairs. Measured while each is within 1 mm of its height. Held
    # only until its tip had risen 6 mm, the toe tip slid 6.5 mm on the straight course and 5.6 on the zigzag.
    balls, tips = rolloff_slides(course_walks[name, True], library_legs(library))
    assert max(balls) <= 0.005, f"{name}: the ball slides {1000 * max(balls):.1f} mm"
    assert max(tips) <= 0.004, f"{name}: the toe tip slides {1000 * max(tips):.1f} mm"


# Steps of unlike lengths (0.2 to 0.9 m): where the trailing leg cannot reach a held foot's pivot, the foot was
# let go along the ground, its toe tip sliding 39 mm at 60 fps.
UNLIKE_LENGTHS = [{"foot": "left", "position": [0.063, 0.0, 0.0], "yaw_deg": 0.0}, {"foot": "right", "position": [-0.068, 0.0, 0.142], "yaw_deg": 1.0},
                  {"foot": "left", "position": [0.106, 0.0, 1.022], "yaw_deg": 2.5}, {"foot": "right", "position": [0.01, 0.0, 1.925], "yaw_deg": 3.6},
                  {"foot": "left", "position": [0.279, 0.0, 2.797], "yaw_deg": 6.5}, {"foot": "right", "position": [0.228, 0.0, 3.702], "yaw_deg": 7.8},
                  {"foot": "left", "position": [0.513, 0.0, 4.24], "yaw_deg": 8.1}, {"foot": "right", "position": [0.455, 0.0, 5.153], "yaw_deg": 10.3},
                  {"foot": "left", "position": [0.665, 0.0, 5.25], "yaw_deg": 6.7}, {"foot": "right", "position": [0.531, 0.0, 6.152], "yaw_deg": 1.9},
                  {"foot": "left", "position": [0.696, 0.0, 6.434], "yaw_deg": 4.3}, {"foot": "right", "position": [0.542, 0.0, 6.564], "yaw_deg": 2.1}]


@pytest.mark.parametrize("course, fps", [("unlike", 60), ("long", 30), ("long", 60), ("long", 120)])
def test_a_foot_the_leg_falls_just_short_of_lifts_off_rather_than_slides(library, course, fps):
    """The trailing leg at full reach: the foot goes to the reachable place nearest its held pivot (it lifts),
    not along the ground. 1.05 m steps (clamped to the library's 0.9 m) slid the toe tip 12-18 mm."""
    steps = UNLIKE_LENGTHS if course == "unlike" else [
        {"foot": "left" if i % 2 == 0 else "right", "position": [0.1 if i % 2 == 0 else -0.1, 0.0, 1.05 * i], "yaw_deg": 0.0}
        for i in range(8)]
    walk = synthesize_walk(library, steps, fps=fps)
    balls, tips = rolloff_slides(walk, library_legs(library))
    assert max(balls) <= 0.003 and max(tips) <= 0.003, f"ball {1000 * max(balls):.1f} mm, toe tip {1000 * max(tips):.1f} mm"
    assert walk.motion.turn_speeds().max() < 700.0


def test_a_trailing_leg_held_straight_bends_on_as_its_foot_lifts_off(library):
    # Held at its pivot as the body went on up a rough climb, the trailing leg stood straight until toe-off, its knee
    # turning at 10-60 deg/s, then bent at 740-765 deg/s in a frame as the foot followed its blend up. And where its
    # toe was held to the last, it slid: 12.5 mm on one rough walk.
    knees = [library.skeleton.index(library.rig[f"{foot}_knee"]) for foot in ("left", "right")]
    for seed in (22, 153, 176, 24):
        steps, fps = rough_course(seed)
        walk = synthesize_walk(library, steps, fps=fps)
        knee = float(walk.motion.turn_speeds()[:, knees].max())
        assert knee < 600.0, f"rough walk {seed} at {fps:g} fps: a knee turned at {knee:.0f} deg/s"
        balls, tips = rolloff_slides(walk, library_legs(library))
        assert max(balls + tips) <= 0.006, f"rough walk {seed}: a rolling-off foot slid {1000 * max(balls + tips):.1f} mm"
        m = walk.metrics  # (the foot lifts off its footprint, never off its landing)
        assert m["footprint_horizontal_max_m"] <= 0.001 and m["footprint_vertical_max_m"] <= 0.001


def test_a_foot_leaving_a_winding_walk_rises_before_it_moves_on(library):
    # Turning and changing length every step, a foot's blend carried it on fast at toe-off while its toe tip was
    # still within a millimetre of the ground: it skimmed 13.7 mm in a frame. Its pivot is now held until the tip
    # has risen.
    pos, yaw, steps = np.zeros(2), 0.0, []
    turns = [12, -8, 15, -15, 5, 10, -12, 0, 14, -6, 8, -14]
    lengths = [0.45, 0.7, 0.55, 0.8, 0.5, 0.75, 0.6, 0.4, 0.7, 0.55, 0.65, 0.5]
    for i, (turn, length) in enumerate(zip(turns, lengths)):
        side = 1.0 if i % 2 == 0 else -1.0
        x, z = pos + side * 0.09 * np.array([np.cos(yaw), -np.sin(yaw)])
        steps.append({"foot": "left" if i % 2 == 0 else "right", "position": [float(x), 0.0, float(z)],
                      "yaw_deg": float(np.degrees(yaw))})
        yaw += np.radians(turn)
        pos = pos + length * np.array([np.sin(yaw), np.cos(yaw)])
    walk = synthesize_walk(library, steps)
    balls, tips = rolloff_slides(walk, library_legs(library))
    assert max(balls) <= 0.005 and max(tips) <= 0.01, (max(balls), max(tips))
    assert walk.motion.turn_speeds().max() < 700.0


def test_a_rolling_off_foot_does_not_slide_where_the_step_length_changes(library):
    # From 0.5 m steps to 0.8 m and back, the step's poses start from the previous step's parameters and turn into
    # its own through the roll-off: the toe tip slid 60-66 mm on the ground; held only as far as the leg reached
    # before the body came down for it, 29 mm.
    z, steps = 0.0, []
    for i, length in enumerate([0.5] * 5 + [0.8] * 5 + [0.5] * 4):
        steps.append({"foot": "left" if i % 2 == 0 else "right", "position": [0.1 if i % 2 == 0 else -0.1, 0.0, z], "yaw_deg": 0.0})
        z += length
    walk = synthesize_walk(library, steps)
    balls, tips = rolloff_slides(walk, library_legs(library))
    assert max(balls) <= 0.005 and max(tips) <= 0.01, (max(balls), max(tips))
    assert walk.motion.turn_speeds().max() < 700.0


@pytest.mark.parametrize("seed", [3, 14, 165, 84])
def test_a_rolling_off_foot_does_not_slide_on_a_steep_climb_after_an_unlike_step(library, seed):
    # Rough walks (rises up to 0.25 m a step, turns up to 30 degrees) where a step carries over from one of another
    # length: held at most 4 cm on a climb, then let go as its tip rose, the toe tip slid 48-60 mm on the ground
    # (seeds 3, 14 and 165); where the trailing leg fell short of the held pivot, 41 mm in a frame (seed 84).
    steps, fps = rough_course(seed)
    walk = synthesize_walk(library, steps, fps=fps)
    balls, tips = rolloff_slides(walk, library_legs(library))
    assert max(balls) <= 0.005 and max(tips) <= 0.005, (max(balls), max(tips))
    assert walk.motion.turn_speeds().max() < 700.0


SHARP_TURN = [{"foot": "left", "position": [0.057, 0.0, -0.105], "yaw_deg": 61.5}, {"foot": "right", "position": [0.59, 0.0, 0.457], "yaw_deg": 61.5},
              {"foot": "left", "position": [1.362, 0.0, 0.604], "yaw_deg": 61.5}, {"foot": "right", "position": [1.779, 0.0, 1.103], "yaw_deg": 61.5},
              {"foot": "left", "position": [1.963, 0.0, 1.128], "yaw_deg": -28.5}, {"foot": "right", "position": [1.842, 0.0, 0.987], "yaw_deg": -118.5},
              {"foot": "left", "position": [1.115, 0.0, 0.865], "yaw_deg": -118.5}, {"foot": "right", "position": [0.594, 0.0, 0.308], "yaw_deg": -118.5},
              {"foot": "left", "position": [-0.101, 0.0, 0.204], "yaw_deg": -118.5}, {"foot": "right", "position": [-0.617, 0.0, -0.35], "yaw_deg": -118.5},
              {"foot": "left", "position": [-1.409, 0.0, -0.508], "yaw_deg": -118.5}]


@pytest.mark.parametrize("fps", [120, 240])
def test_a_pivot_let_go_beyond_the_legs_reach_does_not_snap_the_foot_back(library, fps):
    # Turning back over two footsteps from 0.7-0.9 m strides: after toe-off the held pivot lay beyond the swing leg's
    # reach, and the cut that keeps it short (for good, once made) took it away in a frame: the ankle turned at 682
    # and 834 deg/s for a frame (926 at 120 fps with the pivot let go over the swing, the ankle 5 cm back in a frame).
    # It now goes to the nearest place the leg reaches.
    walk = synthesize_walk(library, SHARP_TURN, fps=fps)
    assert walk.motion.turn_speeds().max() < 650.0


@pytest.mark.parametrize("before, after", [(0.5, 0.8), (0.8, 0.5)])
def test_the_pelvis_speeds_up_or_slows_down_without_a_lurch_where_the_step_length_changes(library, before, after):
    # A longer step's pelvis starts farther behind its stance foot and goes faster. Turned onto it with the pose's
    # carry-over share (a third of a second), the pelvis slowed from 0.94 to 0.57 m/s before it sped up to 1.43
    # (0.5 to 0.8 m steps), or sped up to 1.82 before it slowed to 0.94 (0.8 to 0.5). With foot locking it now goes
    # from one speed to the other within the step.
    z, steps = 0.0, []
    for i, length in enumerate([before] * 6 + [after] * 6):
        steps.append({"foot": "left" if i % 2 == 0 else "right", "position": [0.1 if i % 2 == 0 else -0.1, 0.0, z], "yaw_deg": 0.0})
        z += length
    walk = synthesize_walk(library, steps)
    speed = np.linalg.norm(np.diff(walk.motion.root_positions[:, [0, 2]], axis=0), axis=1) * walk.motion.fps
    steady = sorted(float(np.median(speed[s["start_frame"]:s["end_frame"]])) for s in (walk.steps[4], walk.steps[8]))
    change = speed[walk.steps[5]["start_frame"]:walk.steps[7]["end_frame"]]
    assert steady[0] - 0.1 <= change.min() and change.max() <= steady[1] + 0.15, (steady, change.min(), change.max())


@pytest.mark.parametrize("over_terrain", [False, True])
def test_stepping_down_off_a_box_the_foot_does_not_fly_high(library, over_terrain):
    # The step down's blend takes off a step above its stance (a steady descent), and the carry-over from the
    # level step before covers only part of the swing: the foot flew 33 cm over the box top. Now 8 cm without a
    # terrain, 17 cm over one (let go sooner there, for the stairs' nosings).
    from engine.feet import sole_points

    heights = [0.25] * 4 + [0.0] * 5
    steps = [{"foot": "left" if i % 2 == 0 else "right", "position": [0.1 if i % 2 == 0 else -0.1, y, 0.6 * i],
              "yaw_deg": 0.0} for i, y in enumerate(heights)]
    terrain = None
    if over_terrain:  # the box's edge 15 cm past the last footprint on it
        zs = -0.6 + 0.02 * np.arange(300)
        heights_m = np.where(zs < 1.95, 0.25, 0.0)[:, None] * np.ones((1, 51))
        terrain = {"heightfield": {"origin": [-0.5, -0.6], "cell_m": 0.02, "heights": heights_m.tolist()}}
    walk, legs = synthesize_walk(library, steps, terrain=terrain), library_legs(library)
    grot, gpos = walk.motion.global_transforms()
    down = next(s for s in walk.steps if s["footstep"] == 4)  # off the box, from its top
    leg, frames = legs[down["foot"]], np.arange(down["start_frame"], down["end_frame"] + 1)
    sole = gpos[frames, None, leg.ankle] + sole_points(leg, walk.motion.skeleton, grot[frames, leg.ankle],
                                                       walk.motion.rotations[frames, leg.toe])
    assert sole[..., 1].min(axis=1).max() - 0.25 <= (0.2 if over_terrain else 0.12)
    assert walk.motion.turn_speeds().max() < 650.0  # (the second foot's step down: 585-601 deg/s)
    assert walk.metrics["footprint_vertical_max_m"] <= 0.01
    if over_terrain:
        assert walk.metrics["swing_terrain_penetration_max_m"] <= 0.002


def test_without_a_terrain_a_foot_clears_the_footprint_it_left(library):
    # Without a terrain the floor under a flying foot was the lowest of its step's footprints: leaving one 2 cm
    # above the one it stood beside (a rough walk at 120 fps, its fifth footstep), the toe skimmed the level it
    # left for 18 cm after toe-off, at most 1 mm over it.
    steps, fps = rough_course(92)
    balls, tips = rolloff_slides(synthesize_walk(library, steps, fps=fps), library_legs(library))
    assert max(balls) <= 0.005 and max(tips) <= 0.01, (max(balls), max(tips))


def _sidestep_course(pairs=6, stride=0.3):
    # strafing left: each foot steps `stride` to the side, none ahead
    steps = []
    for k in range(pairs):
        steps.append({"foot": "left", "position": [0.1 + stride * k, 0.0, 0.0], "yaw_deg": 0.0})
        steps.append({"foot": "right", "position": [-0.05 + stride * k, 0.0, 0.0], "yaw_deg": 0.0})
    return steps


def test_a_sidestepping_walk_keeps_its_body_and_feet_to_their_footprints(library):
    # Footprints to the side, none ahead: every step is clamped to the library's shortest forward one (0.3 m).
    # Blended as that step and pulled back onto its footprints, the body rocked 17 cm forward and back every
    # step and the swing foot looped 17 cm ahead of them; a clamped step's body and swing foot now go on
    # toward its footprints.
    steps = _sidestep_course()
    walk = synthesize_walk(library, steps)
    assert all(s["clamped"] for s in walk.steps)
    g = global_positions(walk.motion)
    # from the first frame: the first step, from no footprint, now comes from where a walk of such steps would
    # (it came from behind, and the body went 15 cm forward before it stood still)
    assert np.ptp(walk.motion.root_positions[:, 2]) < 0.02
    for s in walk.steps[1:]:
        ankle = g[s["start_frame"]:s["end_frame"] + 1, walk.motion.skeleton.index(library.rig[f"{s['foot']}_ankle"])]
        assert np.abs(ankle[:, 2]).max() < 0.1  # (the heel rising ahead of the toes takes it 7-9 cm forward)
    assert walk.motion.turn_speeds().max() < 520.0
    assert walk.metrics["footprint_horizontal_max_m"] <= 0.01 and walk.metrics["foot_skate_max_m"] <= 0.005


@pytest.mark.parametrize("fps", [60.0, 144.0])
def test_after_one_long_stride_the_body_goes_on_without_dropping(library, fps):
    # One 1.2 m stride among 0.65 m ones, clamped to the library's longest (0.9 m) and carried on toward its
    # footprint. The next step's blend went on at its own pace while its trailing foot stood 30 cm farther back
    # than the blend took off: the body came down 12-14 cm more within 80 ms (down at 2.8-3.5 m/s), the landing knee
    # turned at 820-1,170 deg/s and the body surged forward at 2.4 m/s.
    zs = np.cumsum([0.0] + [0.65] * 4 + [1.2] + [0.65] * 4)
    steps = [{"foot": "left" if i % 2 == 0 else "right", "position": [0.1 if i % 2 == 0 else -0.1, 0.0, float(z)],
              "yaw_deg": 0.0} for i, z in enumerate(zs)]
    walk = synthesize_walk(library, steps, fps=fps)
    assert [s["clamped"] for s in walk.steps] == [s["footstep"] == 5 for s in walk.steps]
    root = walk.motion.root_positions
    landed = next(s for s in walk.steps if s["footstep"] == 5)["end_frame"]
    after = root[landed:landed + int(0.15 * fps), 1]
    assert root[landed, 1] - after.min() < 0.06  # (a lunge's body is low already where it lands)
    assert np.abs(np.diff(root[:, 1])).max() * fps < 2.0
    assert np.linalg.norm(np.diff(root[:, [0, 2]], axis=0), axis=1).max() * fps < 2.0
    assert walk.motion.turn_speeds().max() < 700.0
    assert walk.metrics["footprint_horizontal_max_m"] <= 0.01 and walk.metrics["foot_skate_max_m"] <= 0.005
    assert not walk.metrics["unreachable"]


def test_a_rolling_off_foot_cut_short_at_toe_off_does_not_jump_aside(library):
    # Long strides that turn (each clamped to 0.9 m, the body carried on toward the footprints): the leg fell short
    # of the held pivot on the last frame before toe-off, which cut it there and not in the next frame (in flight
    # it goes to the nearest place the leg reaches). The ankle went 2 cm aside and back in two frames, 145 m/s².
    xz_yaw = [(0.127, 0.0, 0.0), (-0.127, 0.649, 0.0), (0.055, 1.735, -7.56), (-0.458, 2.456, -30.72),
              (-0.64, 3.344, -24.96), (-1.311, 4.181, -24.96)]
    steps = [{"foot": "left" if i % 2 == 0 else "right", "position": [x, 0.0, z], "yaw_deg": yaw}
             for i, (x, z, yaw) in enumerate(xz_yaw)]
    walk, legs = synthesize_walk(library, steps), library_legs(library)
    gpos = global_positions(walk.motion)
    for s in walk.steps[1:]:
        ankle = gpos[s["start_frame"]:s["end_frame"] + 1, legs[s["foot"]].ankle]
        acceleration = np.linalg.norm(np.diff(ankle, 2, axis=0), axis=-1) * walk.motion.fps**2
        assert acceleration.max() < 70.0, (s["footstep"], acceleration.max())  # (34-50 m/s² at most in each step)


def test_stepping_in_place_keeps_the_body_still(library):
    # Every footprint beside the first two: the blend's body went 0.3 m forward every step and came back across
    # the join, rocking 17 cm.
    steps = [{"foot": "left" if i % 2 == 0 else "right", "position": [0.1 if i % 2 == 0 else -0.1, 0.0, 0.0],
              "yaw_deg": 0.0} for i in range(8)]
    walk = synthesize_walk(library, steps)
    assert np.ptp(walk.motion.root_positions[:, 2]) < 0.01  # the first step too (15 cm forward)
    assert walk.motion.turn_speeds().max() < 520.0
    assert walk.metrics["footprint_horizontal_max_m"] <= 0.01 and walk.metrics["foot_skate_max_m"] <= 0.005


def test_walking_backwards_turns_no_joint_fast(library):
    # Every step clamped to a 0.3 m forward one, each 0.6 m from its footprint: the landing's correction moved the
    # foot back in the last tenth of a second and the knee turned at 885 deg/s, and the body went forward at
    # 0.58 m/s within each step and back at up to 3 m/s across its joins. Now it goes back at an even 0.58 m/s.
    steps = [{"foot": "left" if i % 2 == 0 else "right", "position": [0.1 if i % 2 == 0 else -0.1, 0.0, -0.3 * i],
              "yaw_deg": 0.0} for i in range(8)]
    walk = synthesize_walk(library, steps)
    assert walk.motion.turn_speeds().max() < 700.0
    assert np.ptp(np.diff(walk.motion.root_positions[:, 2])) * walk.motion.fps < 0.2  # the first step went forward
    assert walk.metrics["footprint_horizontal_max_m"] <= 0.01 and walk.metrics["foot_skate_max_m"] <= 0.005


def test_the_body_comes_down_without_a_jolt_where_a_step_begins(library):
    # Walking backwards (every step clamped to a 0.3 m forward one) the standing leg needs the body far down.
    # What a step's smoothing sees coming grew in as the larger of it and the need: where they crossed the body
    # dropped 7 mm in a frame onto the straight knee, which turned at 1,034 deg/s.
    xz = [(0.1 if i % 2 == 0 else -0.1, -0.3 * i) for i in range(8)]
    steps = [{"foot": "left" if i % 2 == 0 else "right", "position": [x, 0.0, z], "yaw_deg": 0.0} for i, (x, z) in enumerate(xz)]
    walk = synthesize_walk(library, steps)
    assert walk.motion.turn_speeds().max() < 950.0
    assert walk.metrics["footprint_horizontal_max_m"] <= 0.01 and walk.metrics["footprint_vertical_max_m"] <= 0.01


def test_the_toe_clears_the_floor_after_toe_off(course_walks, library):
    # In human walking the toe clears level ground by 1-2 cm in swing. It skimmed it at 2.5 mm for a tenth of a second just
    # after toe-off (the generator's swing kept the sole 1 cm over the ground only where no toe was).
    from engine.footlock import foot_points

    walk = course_walks["straight", True]
    motion, legs = walk.motion, library_legs(library)
    lowest = []
    for s in walk.steps[1:-1]:
        leg = legs[s["foot"]]
        a, b = s["start_frame"], s["end_frame"]
        frames = np.arange(a + int(0.3 * (b - a)), a + int(0.6 * (b - a)))  # from just after toe-off to mid-swing
        _, _, points = foot_points(motion.skeleton, leg, motion.root_positions[frames], motion.rotations[frames])
        lowest.append(points[..., 1].min())
    assert min(lowest) >= 0.005, f"the toe {1000 * min(lowest):.1f} mm over the floor after toe-off"


@pytest.mark.parametrize("fps", [60, 144])
def test_a_toe_swung_fast_from_toe_off_clears_the_floor(library, fps):
    """Stopping and going (0.65, 0.25, 0.9, 0.25 m steps): a short step, clamped and carried over from a long one,
    swings its foot 0.9 m from toe-off at once; its toe tip skimmed the floor at 1.8-2.8 mm at up to 2.7 m/s,
    where a steady walk's is 12 mm up by 1.5 m/s."""
    from engine.footlock import foot_points

    z = np.cumsum([0.0, 0.65, 0.25, 0.9, 0.25, 0.95, 0.3, 0.25, 0.9, 0.65])
    steps = [{"foot": FEET[i % 2], "position": [0.1 - 0.2 * (i % 2), 0.0, float(z[i])], "yaw_deg": 0.0}
             for i in range(len(z))]
    walk = synthesize_walk(library, steps, fps=fps)
    motion, legs = walk.motion, library_legs(library)
    assert any(s["clamped"] for s in walk.steps)
    for s in walk.steps:
        frames = np.arange(s["start_frame"], s["end_frame"] + 1)
        _, _, points = foot_points(motion.skeleton, legs[s["foot"]], motion.root_positions[frames],
                                   motion.rotations[frames])
        tip = points[:, -1]
        speed = np.r_[0.0, np.linalg.norm(np.diff(tip[:, [0, 2]], axis=0), axis=1) * fps]
        assert tip[speed > 1.5, 1].min() >= 0.008, (s["footstep"], 1000 * tip[speed > 1.5, 1].min())


@pytest.mark.parametrize("degrees", [12.0, 20.0])
def test_a_ball_the_heel_rises_over_stays_put_across_a_slope(library, degrees):
    """Tilted across a slope, a standing foot pitched up over its ball headed aside (its heading taken after the
    tilt), and the ball slid 14 mm across a 20 deg slope as the heel rose (8.5 at 12 deg; 0.3 on level ground)."""
    from engine import quat

    cell, rise = 0.02, np.tan(np.radians(degrees))
    x = -0.6 + cell * np.arange(61)
    heights = np.tile(rise * x, (301, 1))  # heights[k][i]: z = -1 + k cell, x = -0.6 + i cell
    terrain = {"heightfield": {"origin": [-0.6, -1.0], "cell_m": cell, "heights": heights.tolist()}}
    steps = [{"foot": FEET[i % 2], "position": [0.1 - 0.2 * (i % 2), None, 0.6 * i], "yaw_deg": 0.0} for i in range(7)]
    walk = synthesize_walk(library, steps, fps=60, terrain=terrain)
    grot, gpos = walk.motion.global_transforms()
    legs = library_legs(library)
    for before, leaving in zip(walk.steps[1:], walk.steps[2:]):  # the foot stands in `before`, rolls off in `leaving`
        leg = legs[leaving["foot"]]
        frames = np.arange(before["start_frame"], leaving["start_frame"] + 1)
        ball = gpos[frames, leg.ankle] + quat.mul_vec(grot[frames, leg.ankle], leg.ball_local)
        on = np.abs(ball[:, 1] - rise * ball[:, 0]) < 0.002  # on the ground under it
        moved = np.linalg.norm((ball[on] - ball[on][0])[:, [0, 2]], axis=-1).max()
        assert moved <= 0.003, (leaving["footstep"], 1000 * moved)


@pytest.mark.parametrize("name", COURSES)
def test_metrics_are_reported_with_and_without_foot_locking(course_walks, name):
    for locking in (True, False):
        m = course_walks[name, locking].metrics
        assert m["foot_locking"] is locking
        for key in ("footprint_horizontal_max_m", "footprint_vertical_max_m", "foot_skate_max_m",
                    "join_angular_speed_max_deg_s", "inside_angular_speed_max_deg_s"):
            assert np.isfinite(m[key]) and m[key] >= 0
        assert len(m["footprints"]) == len(course_walks[name, locking].footsteps)
        if "terrain" in load_course(name):
            assert "terrain_penetration_max_m" in m
    locked, free = course_walks[name, True].metrics, course_walks[name, False].metrics
    assert locked["footprint_horizontal_max_m"] <= free["footprint_horizontal_max_m"] + 1e-9


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 10_000), n=st.integers(3, 7))
def test_property_random_valid_courses_never_crash_and_stay_planted(library, seed, n):
    rng = np.random.default_rng(seed)
    centre, heading, steps = np.zeros(2), 0.0, []
    for i in range(n):
        foot = "left" if i % 2 == 0 else "right"
        side = 1.0 if foot == "left" else -1.0
        left = np.array([np.cos(heading), -np.sin(heading)])
        x, z = centre + side * 0.1 * left
        steps.append({"foot": foot, "position": [float(x), float(rng.uniform(-0.1, 0.1)), float(z)],
                      "yaw_deg": float(np.degrees(heading))})
        heading += np.radians(rng.uniform(-15, 15))
        centre = centre + rng.uniform(0.4, 0.8) * np.array([np.sin(heading), np.cos(heading)])
    fps = float(rng.choice([24.0, 30.0, 59.94, 60.0, 144.0]))
    planned = plan_walk(library, steps, fps=fps)
    walk = synthesize_walk(library, planned)
    assert walk.motion.frame_count == planned.frames  # (an NDJSON header says it before the frames come)
    assert np.all(np.isfinite(walk.motion.rotations)) and np.all(np.isfinite(walk.motion.root_positions))
    m = walk.metrics
    assert m["footprint_horizontal_max_m"] <= 0.01 and m["footprint_vertical_max_m"] <= 0.01
    assert m["foot_skate_max_m"] <= 0.005


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 10_000))
@example(seed=1)  # these three popped (1,049-1,210 deg/s, joins 1.35-1.65x) before the carry-over and landing reach
@example(seed=15)
@example(seed=60)
def test_property_rough_courses_have_no_pops(library, seed):
    steps, fps = rough_course(seed)
    try:
        walk = synthesize_walk(library, steps, fps=fps)
    except WalkError:  # a step beyond reach: a refusal, not a pop
        assume(False)
    m = walk.metrics
    assert m["footprint_horizontal_max_m"] <= 0.01 and m["footprint_vertical_max_m"] <= 0.01
    assert m["foot_skate_max_m"] <= 0.005 and m["join_to_inside_ratio"] <= 1.5
    assert walk.motion.turn_speeds().max() <= 1000.0


@pytest.mark.parametrize("name", [n for n in COURSES if "terrain" in load_course(n)])
def test_no_pops_at_high_frame_rates(library, name):
    """At 240 fps a one-frame jump stands out: joins stay no faster than inside steps."""
    course = load_course(name)
    walk = synthesize_walk(library, course["footsteps"], fps=240, terrain=course["terrain"])
    speed = walk.motion.turn_speeds().max(axis=1)
    near = np.zeros(len(speed), bool)
    for s in walk.steps[1:]:
        near[s["start_frame"] - 2: s["start_frame"] + 1] = True
    assert speed[near].max() <= 1.5 * speed[~near].max()


@pytest.mark.parametrize("name", COURSES)
def test_foot_locking_adds_no_fast_motion(course_walks, name):
    # Planting the feet moves the legs away from the blend without making any joint turn faster than it does
    # (the stairs were at 1.39x before a step started from the step before and a landing leg reached no further
    # than the blend's)
    locked, free = (course_walks[name, lock].motion.turn_speeds().max() for lock in (True, False))
    assert locked <= 1.1 * free, f"{name}: {locked:.0f} deg/s with locking, {free:.0f} without"


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 10_000), fps=st.sampled_from([24, 30, 50, 60]))
def test_property_random_stepping_stones_keep_feet_planted_and_above_ground(library, seed, fps):
    """Random stones (uneven gaps and heights) as a heightfield; footprint heights come from it."""
    from engine.terrain import Terrain

    rng = np.random.default_rng(seed)
    n = 6
    z = np.concatenate([[0.0], np.cumsum(rng.uniform(0.45, 0.75, n - 1))])
    tops = np.concatenate([[0.0], rng.uniform(-0.12, 0.12, n - 1)])
    cell = 0.025
    xs, zs = -0.5 + cell * np.arange(41), -0.6 + cell * np.arange(int((z[-1] + 1.2) / cell) + 1)
    heights = np.full((len(zs), len(xs)), -0.3)
    steps = []
    for i in range(n):
        x = 0.1 if i % 2 == 0 else -0.1
        heights[np.ix_(np.abs(zs - z[i] - 0.075) <= 0.17, np.abs(xs - x) <= 0.13)] = tops[i]
        steps.append({"foot": "left" if i % 2 == 0 else "right", "position": [x, None, float(z[i])], "yaw_deg": 0.0})
    terrain = {"heightfield": {"origin": [-0.5, -0.6], "cell_m": cell, "heights": heights.tolist()}}
    walk = synthesize_walk(library, steps, fps=fps, terrain=terrain)
    np.testing.assert_allclose([f["position"][1] for f in walk.footsteps], tops, atol=1e-9)
    m = walk.metrics
    assert m["footprint_horizontal_max_m"] <= 0.01 and m["footprint_vertical_max_m"] <= 0.01
    assert m["foot_skate_max_m"] <= 0.005
    ground = Terrain.from_spec(terrain)
    for s in walk.steps:  # mid-swing feet clear the stones
        a, b = s["start_frame"], s["end_frame"]
        frames = np.arange(a + int(0.45 * (b - a)), a + int(0.8 * (b - a)))
        _, pts = foot_geometry(walk.motion, library, s["foot"])
        assert (ground.height_at(pts[frames]) - pts[frames][..., 1]).max() <= 0.002


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 10_000))
def test_property_random_slopes_keep_standing_feet_on_the_plane(library, seed):
    """A random plane (grade up to 20 % in any direction) under a random walk; heights come from it."""
    from engine.terrain import Terrain

    rng = np.random.default_rng(seed)
    grade = rng.uniform(0.03, 0.2) * np.array([np.sin(a := rng.uniform(-np.pi, np.pi)), np.cos(a)])
    cell = 0.1
    xs, zs = -2.0 + cell * np.arange(41), -1.0 + cell * np.arange(61)
    terrain = Terrain([xs[0], zs[0]], cell, grade[0] * xs[None, :] + grade[1] * zs[:, None])
    centre, heading, steps = np.zeros(2), 0.0, []
    for i in range(7):
        foot = "left" if i % 2 == 0 else "right"
        left = np.array([np.cos(heading), -np.sin(heading)])
        x, z = centre + (1.0 if foot == "left" else -1.0) * 0.1 * left
        steps.append({"foot": foot, "position": [float(x), None, float(z)], "yaw_deg": float(np.degrees(heading))})
        heading += np.radians(rng.uniform(-10, 10))
        centre = centre + rng.uniform(0.45, 0.7) * np.array([np.sin(heading), np.cos(heading)])
    walk = synthesize_walk(library, steps, terrain=terrain.to_spec())
    m = walk.metrics
    assert m["footprint_horizontal_max_m"] <= 0.01 and m["footprint_vertical_max_m"] <= 0.01
    assert m["foot_skate_max_m"] <= 0.005 and m["join_to_inside_ratio"] <= 1.5
    # a leg that cannot quite reach (the trailing leg on a steep climb) misses by millimetres at most
    assert max([u["max_gap_m"] for u in m["unreachable"]], default=0.0) <= 0.01
    planes = [parse_footstep(s, i, terrain).slope for i, s in enumerate(steps)]
    np.testing.assert_allclose(planes, np.broadcast_to(grade, (len(steps), 2)), atol=1e-9)
    # every standing foot's heel and toe tip on the plane: none into it, neither lifted off it
    above = sole_ends_above_planes(walk, library, planes)
    assert len(above) == len(steps) - 1
    for j, a in above.items():
        assert a.min() >= -0.002 and a.max() <= 0.004, (j, a.min(), a.max())
