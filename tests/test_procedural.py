"""The procedural step generator: skeleton, exact footprints, chaining, plausibility, mirroring, errors."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from engine import quat
from engine.gait import measure_step
from engine.humanoid import HEEL_POINT
from engine.library import mirror_motion
from engine.procedural import (
    ANKLE_HEIGHT,
    DEFAULT_GRID,
    HUMANOID_FLAT_FOOT,
    HUMANOID_RIG,
    StepParameterError,
    TYPICAL_PARAMS,
    generate_step,
    humanoid_skeleton,
    knee_cycle,
    step_checks,
    step_duration,
    step_transform,
)

NAMES = tuple(DEFAULT_GRID)  # the built-in domain: forward, lateral, rise, turn
LO = np.array([min(DEFAULT_GRID[n]) for n in NAMES])
HI = np.array([max(DEFAULT_GRID[n]) for n in NAMES])


def _random_params(count, seed):
    rng = np.random.default_rng(seed)
    return [dict(zip(NAMES, LO + (HI - LO) * rng.random(4))) for _ in range(count)]


CORNERS = [dict(zip(NAMES, c)) for c in itertools.product(*zip(LO, HI))]
SAMPLE = CORNERS + _random_params(24, 7) + [{}]


def test_skeleton_is_an_adult_in_a_t_pose():
    sk = humanoid_skeleton()
    assert 20 <= sk.joint_count <= 30
    for name in ("Hips", "Spine", "Spine1", "Spine2", "Neck", "Head"):
        sk.index(name)
    for side, part in itertools.product(("Left", "Right"),
                                        ("Shoulder", "Arm", "ForeArm", "Hand", "UpLeg", "Leg", "Foot", "ToeBase")):
        sk.index(side + part)
    gpos = sk.offsets.copy()
    for j in range(1, sk.joint_count):
        gpos[j] += gpos[sk.parents[j]]
    head_top = gpos[sk.index("Head")] + sk.end_sites[sk.index("Head")]
    assert 1.70 <= head_top[1] <= 1.80
    assert np.isclose(gpos[sk.index("LeftFoot"), 1], ANKLE_HEIGHT)
    tip = gpos[sk.index("LeftToeBase")] + sk.end_sites[sk.index("LeftToeBase")]
    assert abs(tip[1]) < 1e-9  # flat foot: the toe tip is on the ground
    assert gpos[sk.index("LeftHand"), 0] > 0.6 and -gpos[sk.index("RightHand"), 0] > 0.6  # arms out along ±X
    for name in sk.names:
        if name.startswith("Left"):
            right = sk.index("Right" + name[4:])
            assert np.allclose(gpos[sk.index(name)] * [-1, 1, 1], gpos[right])
    assert set(HUMANOID_RIG.values()) <= set(sk.names)


@pytest.mark.parametrize("foot", ["left", "right"])
def test_measured_parameters_equal_the_requested_ones(foot):
    for p in SAMPLE + [{"forward_m": 0.1, "lateral_m": -0.05, "turn_deg": 70.0}]:
        motion, keys = generate_step(p, foot, 60)
        want = np.array([{**TYPICAL_PARAMS, **p}[n] for n in NAMES])
        got = measure_step(motion, keys, HUMANOID_RIG, foot, ANKLE_HEIGHT, HUMANOID_FLAT_FOOT)
        assert np.allclose(got, want, atol=1e-6), (p, got)


def test_keytimes_follow_the_gait_cycle():
    for p in SAMPLE:
        motion, k = generate_step(p, "left", 60)
        assert k[0] == 0.0 and np.all(np.diff(k) > 0)
        assert np.isclose(k[-1], motion.duration)  # heel strike on the last frame
        assert 0.15 <= k[1] / k[-1] <= 0.25  # toe-off ~20 % in
        assert k[1] < k[2] < k[-1]
    # K2: the swing ankle passes the stance ankle (along the stance foot's forward axis).
    motion, k = generate_step({}, "left", 120)
    z = motion.at_times(k[2:3]).global_positions()[0]
    sk = motion.skeleton
    assert abs(z[sk.index("LeftFoot"), 2] - z[sk.index("RightFoot"), 2]) < 0.02


def test_duration_grows_with_length_and_rise_within_human_cadence():
    level = [step_duration({"forward_m": f}) for f in (0.4, 0.6, 0.8)]
    assert np.all(np.diff(level) > 0)
    assert 0.5 <= step_duration({"forward_m": 0.6}) <= 0.6 <= step_duration({"forward_m": 0.9}) <= 0.65
    assert step_duration({"rise_m": 0.17}) > step_duration({"rise_m": 0.0}) + 0.1
    assert step_duration({"rise_m": -0.17}) > step_duration({"rise_m": 0.0}) + 0.1


@pytest.mark.parametrize("p", [{}, {"forward_m": 0.4, "rise_m": 0.17}, {"forward_m": 0.85, "lateral_m": 0.3,
                                                                      "rise_m": -0.2, "turn_deg": 30.0}])
def test_steps_chain_end_pose_is_next_start_pose(p):
    """Steady state: the end of a left step, in the landing footprint's frame, is the start of a right step."""
    left, _ = generate_step(p, "left", 60)
    right, _ = generate_step(p, "right", 60)
    pos, yaw = step_transform(p, "left")
    end = left.global_positions()[-1]
    end_local = quat.mul_vec(quat.from_yaw(-yaw), end - pos)
    start = right.global_positions()[0]
    assert np.abs(end_local - start).max() < 1e-6
    # ... and moves on without a kink: the root's second difference across the join is no larger than inside.
    joined = np.concatenate([quat.mul_vec(quat.from_yaw(-yaw), left.root_positions[:-1] - pos), right.root_positions])
    second = np.linalg.norm(joined[:-2] - 2 * joined[1:-1] + joined[2:], axis=-1)
    join = left.frame_count - 2
    inside = np.delete(second, [join - 1, join, join + 1])
    assert second[join] <= 1.5 * inside.max() + 1e-9


@pytest.mark.parametrize("foot", ["left", "right"])
def test_plausibility_across_the_domain(foot):
    for p in SAMPLE:
        motion, keys = generate_step(p, foot, 60)
        c = step_checks(motion, keys, foot, p)
        rise = {**TYPICAL_PARAMS, **p}["rise_m"]
        assert c["stance_drift_m"] < 0.001, (p, c)
        assert c["swing_clearance_m"] >= 0.03, (p, c)
        assert c["penetration_m"] < 0.001, (p, c)
        assert c["knee_min_deg"] >= 0.0, (p, c)  # never hyperextended
        assert c["knee_max_deg"] <= (110.0 if abs(rise) <= 0.2 else 140.0), (p, c)  # 30 cm risers: deep flexion
        assert c["max_speed_deg_s"] < 1000.0, (p, c)  # no pops anywhere in the domain
        assert c["max_knee_speed_deg_s"] < 600.0, (p, c)  # no jolt at toe-off, even up 30 cm risers


def test_typical_level_walking_is_within_gait_lab_ranges():
    for p in [{"forward_m": f, "lateral_m": w, "turn_deg": t}
              for f, w, t in itertools.product((0.5, 0.65, 0.8), (0.08, 0.15), (-15.0, 0.0, 15.0))]:
        motion, keys = generate_step(p, "left", 60)
        c = step_checks(motion, keys, "left", p)
        assert c["max_knee_speed_deg_s"] < 450.0, (p, c)
        assert 50.0 <= c["knee_max_deg"] <= 70.0, (p, c)  # peak swing knee flexion 60-65°
        if p["forward_m"] <= 0.7:  # pelvis excursion 4-5 cm peak to peak at comfortable steps, less when slow
            assert 0.02 <= np.ptp(motion.root_positions[:, 1]) <= 0.06, (p, np.ptp(motion.root_positions[:, 1]))
        for side in ("Left", "Right"):  # elbows flexed 20-40 deg, more at faster speeds (they swung 10-30)
            elbow = np.degrees(quat.angle(motion.rotations[:, motion.skeleton.index(side + "ForeArm")]))
            assert 15.0 <= elbow.min() and elbow.max() <= 45.0 and 20.0 <= elbow.mean() <= 40.0, (p, side, elbow.min(), elbow.max())
    for p in ({"forward_m": 0.32, "rise_m": 0.17}, {"forward_m": 0.32, "rise_m": -0.17}, {"forward_m": 0.8}):
        motion, keys = generate_step(p, "left", 60)
        c = step_checks(motion, keys, "left", p)
        assert -45.0 <= c["ankle_min_deg"] and c["ankle_max_deg"] <= 50.0, (p, c)  # ankle within its range
        assert c["knee_max_deg"] <= 100.0, (p, c)  # stairs: swing knee up to 90-100°
    motion, keys = generate_step({}, "left", 60)
    grot, gpos = motion.global_transforms()
    sk = motion.skeleton
    up = quat.mul_vec(grot[:, sk.index("Head")], [0.0, 1.0, 0.0])
    assert np.degrees(np.arccos(np.clip(up[:, 1], -1, 1))).max() < 15.0  # head nearly level
    # Arms swing opposite to the legs: at K0 the right foot is ahead, so the left hand is ahead.
    hands = gpos[:, sk.index("LeftHand"), 2] - gpos[:, sk.index("RightHand"), 2]
    assert hands[0] > 0.1 and hands[-1] < -0.1
    # Pelvis highest near mid-stance and swaying toward the stance (right, -X) foot there.
    mid = int(np.argmax(motion.root_positions[:, 1]))
    assert 0.3 < mid / motion.frame_count < 0.7
    assert motion.root_positions[mid, 0] < motion.root_positions[0, 0] - 0.005


@pytest.mark.parametrize("forward", [0.5, 0.6, 0.7])
def test_knee_flexes_through_pre_swing_without_reversing(forward):
    # In human walking the knee lands nearly straight, flexes 15-20° in loading, extends in mid-stance, then
    # flexes steadily from terminal stance through toe-off (35-40°) to its swing peak (60-65°).
    for lateral, turn in itertools.product((0.08, 0.15), (-15.0, 0.0, 15.0)):
        p = {"forward_m": forward, "lateral_m": lateral, "turn_deg": turn}
        knee, _, phase = knee_cycle(p)
        assert knee[0] <= 20.0, (p, knee[0])  # heel strike
        assert knee[np.argmin(np.abs(phase - 0.5))] <= 36.0, p  # the other heel strikes
        rising = knee[(phase >= 0.35) & (phase <= phase[np.argmax(knee)])]
        assert np.max(np.maximum.accumulate(rising) - rising) <= 3.0, p  # no extension on the way to the peak


@pytest.mark.parametrize("params", [{"forward_m": 0.3}, {"forward_m": 0.5}, {"forward_m": 0.7}, {"forward_m": 0.8},
                                    {"forward_m": 0.7, "rise_m": -0.12}, {"forward_m": 0.5, "lateral_m": 0.3, "turn_deg": 30}])
def test_the_knee_turns_at_heel_strike_without_a_kink(params):
    # The knee extends into heel strike and flexes in loading. The heel arriving at 0.3 of the flight's mean speed
    # (and the ankle 0.3 m/s down) stopped dead on contact, and the knee's speed jumped by 420-630 deg/s from the
    # swing's last frame to the stance's first at 120 fps; arriving slower, by 280-350, as the ankle still stopped
    # dead there. It now lands going on as it rolls down about the heel.
    knee, _, _ = knee_cycle(params, 120.0)  # from the left heel strike to the next
    jump = ((knee[1] - knee[0]) - (knee[-1] - knee[-2])) * 120.0
    assert jump <= 240.0, jump


def test_right_step_is_the_mirror_image_of_the_left_step():
    for p in SAMPLE[:6]:
        left, kl = generate_step(p, "left", 60)
        right, kr = generate_step(p, "right", 60)
        assert np.allclose(kl, kr)
        mirrored = mirror_motion(left)
        assert np.allclose(mirrored.global_positions(), right.global_positions(), atol=1e-9)
        sk = left.skeleton
        l_ankle = left.global_positions()[:, sk.index("LeftFoot")]
        r_ankle = right.global_positions()[:, sk.index("RightFoot")]
        assert np.allclose(l_ankle * [-1, 1, 1], r_ankle, atol=1e-9)


def test_heel_strike_rolls_down_about_the_heel():
    motion, keys = generate_step({}, "left", 120)
    grot, gpos = motion.global_transforms()
    sk = motion.skeleton
    ankle = gpos[:, sk.index("RightFoot")]
    heel = ankle + quat.mul_vec(grot[:, sk.index("RightFoot")], HEEL_POINT)
    assert heel[0, 1] < 1e-6 and ankle[0, 1] > ANKLE_HEIGHT + 0.005  # heel on the ground, toe up
    rolling = motion.times <= 0.2 * keys[-1] + 1e-9
    flat_heel = HEEL_POINT * [1, 0, 1]  # where the flat foot's heel rests on the footprint
    assert np.abs(heel[rolling] - flat_heel).max() < 1e-9  # the heel stays put ...
    assert ankle[0, 2] < -0.015  # ... while the ankle, behind its footprint at the strike, rolls forward
    after_roll = np.flatnonzero(motion.times >= 0.2 * keys[-1] - 1e-9)[0]
    assert np.allclose(ankle[after_roll], [0.0, ANKLE_HEIGHT, 0.0], atol=1e-6)
    flat = (motion.times >= 0.2 * keys[-1] - 1e-9) & (motion.times <= 0.5 * keys[-1])
    assert np.abs(ankle[flat] - [0.0, ANKLE_HEIGHT, 0.0]).max() < 1e-9


@pytest.mark.parametrize(
    "params, foot, fps, match",
    [
        ({"forward": 0.5}, "left", 60, "unknown step parameter"),
        ({"forward_m": float("nan")}, "left", 60, "finite"),
        ({"turn_deg": "wide"}, "left", 60, "number"),
        ({}, "middle", 60, "foot"),
        ({}, "left", 0, "fps"),
        ({"turn_deg": 180}, "left", 60, "turn_deg"),
    ],
)
def test_bad_input_is_a_clear_value_error(params, foot, fps, match):
    with pytest.raises(StepParameterError, match=match):
        generate_step(params, foot, fps)
    assert issubclass(StepParameterError, ValueError)


def test_the_swing_foot_passes_the_stance_foot_at_a_keytime_that_moves_smoothly_with_the_step():
    # A short step turning inward leaves level with the stance foot or ahead of it: its K2 came 3 % into the
    # flight at 0.2 m wide and half-way at 0.25 m, and blends between such steps raced through that phase.
    from engine.procedural import FLIGHT, PASS_SHARE, TOE_OFF

    for turn in (-45.0, 0.0, 45.0):
        shares = []
        for lateral in np.linspace(0.05, 0.35, 31):
            params = {"forward_m": 0.3, "lateral_m": float(lateral), "rise_m": 0.0, "turn_deg": turn}
            _, keys = generate_step(params, "left", 120)
            shares.append((keys[2] / keys[3] - TOE_OFF) / FLIGHT)
        shares = np.array(shares)
        assert np.all((shares >= PASS_SHARE - 1e-9) & (shares <= 1 - PASS_SHARE + 1e-9)), (turn, shares)
        assert np.abs(np.diff(shares)).max() < 0.05, (turn, shares)


@pytest.mark.parametrize("turn", [-45.0, 0.0, 45.0])
def test_the_swing_foot_passes_on_its_own_side_of_the_stance_foot(turn):
    # A long step turning sharply outward swung the foot across to the stance foot's other side (27 cm over at
    # 0.9 m), through the stance leg.
    for forward, lateral in itertools.product((0.3, 0.6, 0.9), (0.05, 0.2, 0.35)):
        params = {"forward_m": forward, "lateral_m": lateral, "rise_m": 0.0, "turn_deg": turn}
        motion, keys = generate_step(params, "left", 120)
        gpos = motion.global_positions()
        names = motion.skeleton.names
        swing, stance = gpos[:, names.index("LeftFoot")], gpos[:, names.index("RightFoot")]
        flight = np.arange(motion.frame_count) / motion.fps > keys[1]
        alongside = flight & (np.abs(swing[:, 2] - stance[:, 2]) < 0.05)
        if not alongside.any():  # (a short inward turn's foot leaves ahead of the stance foot: passed already)
            assert np.all(swing[flight, 2] > stance[flight, 2]), params
            continue
        assert (swing[alongside, 0] - stance[alongside, 0]).min() > 0.06, params  # left of it (+X), clear of it
