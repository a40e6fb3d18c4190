"""Captured walking cut into steps (heel strike to heel strike): keytimes, parameters, steadiness checks,
each step normalised into its stance frame with its stance foot held flat; near-duplicates merged."""

# K0 and K3 are the heel strikes once the ankle has settled (a few frames later, foot flat), so the measured
# footprints are where the ankles then stand; K1 is the swing toe-off, K2 the swing ankle passing the stance one.

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from . import quat
from .contacts import FootContacts
from .easing import smoothstep
from .footlock import FootTarget, chain_transforms, lock_legs, make_legs
from .gait import STEP_PARAMETERS, footprint, measure_step, rig_indices, step_parameters
from .motion import Motion


@dataclass(frozen=True)
class SteadySettings:
    """What counts as a steady walking step (metres, seconds, degrees)."""

    min_duration_s: float = 0.35
    max_duration_s: float = 1.2
    min_forward_m: float = 0.2  # shorter steps are shuffles
    max_turn_deg: float = 35.0  # more in one step is turning on the spot
    max_double_support: float = 0.45  # fraction of the step before toe-off; more is starting from standing
    min_speed_ratio: float = 0.6  # hips speed, last third over first third (or inverse): below is starting/stopping
    max_stance_slide_m: float = 0.05  # the stance ankle's ground point drifting more is a slide


@dataclass
class Step:
    """One heel strike -> heel strike of a clip, with its verdict (`reason` None when accepted)."""

    clip: str
    swing_foot: str
    frames: np.ndarray  # (4,) K0..K3 in the clip's frames (K2 fractional)
    keytimes: np.ndarray  # (4,) seconds from K0
    params: np.ndarray  # (4,) forward_m, lateral_m, rise_m, turn_deg
    reason: str | None = None
    motion: Motion | None = None  # frames K0..K3 in the stance frame (accepted steps only)
    merged_into: str | None = None
    skate: float = 0.0  # metres of stance-foot skate removed
    strikes: tuple[int, int] = (-1, -1)  # the heel strikes (clip frames) whose settled frames are K0 and K3

    @property
    def name(self) -> str:
        return f"{self.clip}@{int(self.frames[0])}-{int(self.frames[-1])}"

    def describe(self) -> dict:
        return {
            "name": self.name,
            "swing_foot": self.swing_foot,
            "frames": [round(float(f), 2) for f in self.frames],
            "heel_strikes": list(self.strikes),
            "params": dict(zip(STEP_PARAMETERS, [round(float(p), 4) for p in self.params])),
            **({"reason": self.reason} if self.reason else {"stance_skate_removed_m": round(self.skate, 4)}),
            **({"merged_into": self.merged_into} if self.merged_into else {}),
        }


def foot_points(motion: Motion, rig: Mapping[str, str]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per foot, the ankle track and the toe-tip track (the toe joint's end site, else the toe joint), (F, 3)."""
    grot, gpos = motion.global_transforms()
    out = {}
    for foot in ("left", "right"):
        a = motion.skeleton.index(rig[f"{foot}_ankle"])
        t = motion.skeleton.index(rig[f"{foot}_toe"])
        tip = gpos[:, t]
        if t in motion.skeleton.end_sites:
            tip = tip + quat.mul_vec(grot[:, t], motion.skeleton.end_sites[t])
        out[foot] = (gpos[:, a], tip)
    return out


def stance_frame_motion(motion: Motion, position: np.ndarray, yaw: float) -> Motion:
    """The motion moved so that `position` is the origin and heading `yaw` faces +Z."""
    turn = quat.from_yaw(-yaw)
    root = quat.mul_vec(turn, motion.root_positions - position)
    rot = motion.rotations.copy()
    rot[:, 0] = quat.mul(turn, rot[:, 0])
    trans = None
    if motion.translations is not None:
        trans = motion.translations.copy()
        trans[:, 0] = root
    return Motion(motion.skeleton, motion.fps, root, rot, trans)


def find_steps(
    clip: str,
    motion: Motion,
    rig: Mapping[str, str],
    contacts: Mapping[str, FootContacts],
    ankle_height: float,
    settings: SteadySettings | None = None,
    frame_offset: int = 0,
) -> list[Step]:
    """Every heel strike -> next heel strike of the clip as a Step, accepted or rejected with the reason."""
    s = settings or SteadySettings()
    fps = motion.fps
    gpos = motion.global_positions()
    idx = rig_indices(motion.skeleton, rig)
    hips = gpos[:, idx["hips"]]
    # A step runs from the stance foot standing to the swing foot standing: each heel strike's settled
    # frame (the ankle at rest, foot flat), where the ankle is over its footprint.
    strikes = sorted((int(f), int(h), foot) for foot, c in contacts.items() for f, h in zip(c.settled, c.strikes))
    cut_short = {int(h) for c in contacts.values() if c.cut_short is not None for h in c.strikes[c.cut_short]}
    steps = []
    for (k0, h0, stance), (k3, h3, swing) in zip(strikes[:-1], strikes[1:]):
        # A settled frame stays before the other foot's toe-off, so both feet stand at K0 and at K3.
        k0 = _before_lift(k0, h0, contacts[swing].toe_offs)
        k3 = _before_lift(k3, h3, contacts[stance].toe_offs)
        frames = np.array([k0, np.nan, np.nan, k3], dtype=float)
        step = Step(clip, swing, frames + frame_offset, (frames - k0) / fps, np.full(4, np.nan),
                    strikes=(h0 + frame_offset, h3 + frame_offset))
        steps.append(step)
        if k3 - k0 <= 0.05 * fps:
            step.reason = "both feet land together (a jump)"
            continue
        if swing == stance:
            step.reason = f"the {swing} foot lands twice in a row (hop or shuffle of the other foot)"
            continue
        if h3 in cut_short:  # (at 30 fps such a step of CMU 35_01 lasted 0.47 s, the same one at 120 fps 0.55)
            step.reason = (f"the clip ends {1000 * (motion.frame_count - 1 - h3) / fps:.0f} ms after its closing heel "
                           f"strike, before the {swing} foot comes to rest: its end is not known")
            continue
        step.reason = _check_and_fill(step, motion, gpos, hips, idx, rig, contacts, ankle_height, s, k0, k3,
                                      stance, swing, frame_offset, min(h3, k3))
    return steps


def _before_lift(settled: int, strike: int, other_toe_offs: np.ndarray) -> int:
    early = [int(f) - 1 for f in other_toe_offs if strike < f <= settled]
    return max(strike, early[0]) if early else settled


def _check_and_fill(step, motion, gpos, hips, idx, rig, contacts, ankle_height, s, k0, k3, stance, swing, offset,
                    strike3):
    fps = motion.fps
    duration = (k3 - k0) / fps
    sw, st = contacts[swing].planted, contacts[stance].planted
    if not sw[k0]:
        return "the swing foot is already in the air at the stance heel strike (no double support: a hop or a run)"
    lifts = [int(f) for f in contacts[swing].toe_offs if k0 < f < k3]
    if not lifts:
        return "the swing foot never leaves the ground"
    k1 = lifts[0]
    flight = int(np.sum(~sw[k0 : k3 + 1] & ~st[k0 : k3 + 1]))
    if flight:
        return f"both feet are off the ground for {flight} frames (a hop, a run or a jump down)"
    if not st[k0 : k3 + 1].all():
        return "the stance foot lifts during the step (a hop)"
    # K2: the swing ankle passes the stance ankle along the stance foot's heading.
    s_pos, s_yaw = footprint(gpos[k0], idx, stance, ankle_height)
    heading = np.array([np.sin(s_yaw), 0.0, np.cos(s_yaw)])
    ahead = (gpos[k1 : k3 + 1, idx[f"{swing}_ankle"]] - gpos[k1 : k3 + 1, idx[f"{stance}_ankle"]]) @ heading
    cross = np.flatnonzero((ahead[:-1] < 0) & (ahead[1:] >= 0))
    step.frames[1] = k1 + offset
    step.keytimes[1] = (k1 - k0) / fps
    if not cross.size:
        return "the swing foot never passes the stance foot (a sideways or backward step)"
    c = int(cross[0])
    k2 = k1 + c + (-ahead[c]) / (ahead[c + 1] - ahead[c])
    step.frames[2] = k2 + offset
    step.keytimes = np.array([0.0, (k1 - k0) / fps, (k2 - k0) / fps, duration])
    step.params = measure_step(motion, step.keytimes + k0 / fps, rig, swing, ankle_height)
    forward, _, _, turn = step.params
    if not s.min_duration_s <= duration <= s.max_duration_s:
        return f"lasts {duration:.2f} s, outside steady walking's {s.min_duration_s}-{s.max_duration_s} s"
    if forward < s.min_forward_m:
        if abs(turn) > s.max_turn_deg / 2:
            return f"turns {turn:.0f} deg while moving only {forward:.2f} m forward (turning on the spot)"
        return f"moves only {forward:.2f} m forward (a shuffle; steady steps reach {s.min_forward_m} m)"
    if abs(turn) > s.max_turn_deg:
        return f"turns {turn:.0f} deg in one step (turning on the spot; at most {s.max_turn_deg:.0f})"
    # Where the swing foot starts is the step before's landing: it must have been a steady step too. Measured
    # where that foot last stood settled (by K0 its heel is up, and a jittery toe can turn its heading 30 degrees).
    stood = [int(f) for f in contacts[swing].settled if f < k0]
    w_pos, w_yaw = footprint(gpos[stood[-1] if stood else k0], idx, swing, ankle_height)
    before = step_parameters(w_pos, w_yaw, s_pos, s_yaw, stance)
    if before[0] < s.min_forward_m or abs(before[3]) > s.max_turn_deg:
        return (f"follows an unsteady step (the swing foot starts {before[0]:.2f} m behind the stance foot, "
                f"turned {before[3]:.0f} deg)")
    if (k1 - k0) / (k3 - k0) > s.max_double_support:
        return (f"double support lasts {100 * (k1 - k0) / (k3 - k0):.0f}% of the step "
                f"(steady walking ~20%, at most {100 * s.max_double_support:.0f}%): starting from standing")
    third = max(1, (k3 - k0) // 3)
    v_first = np.linalg.norm((hips[k0 + third] - hips[k0])[[0, 2]]) * fps / third
    v_last = np.linalg.norm((hips[k3] - hips[k3 - third])[[0, 2]]) * fps / third
    if v_last < s.min_speed_ratio * v_first:
        return f"the hips slow from {v_first:.2f} to {v_last:.2f} m/s (stopping)"
    if v_first < s.min_speed_ratio * v_last:
        return f"the hips speed up from {v_first:.2f} to {v_last:.2f} m/s (starting)"
    # Rolling onto the toe moves the ankle, not the toe; landing moves the toe, not the ankle: a slide
    # moves both. Displacements from mid single support.
    mid = (k1 + strike3) // 2
    points = gpos[k1 : strike3 + 1][:, [idx[f"{stance}_ankle"], idx[f"{stance}_toe"]]][..., [0, 2]]
    slide = float(np.linalg.norm(points - gpos[mid, [idx[f"{stance}_ankle"], idx[f"{stance}_toe"]]][:, [0, 2]], axis=-1).min(axis=1).max())
    if slide > s.max_stance_slide_m:
        return f"the stance foot slides {100 * slide:.0f} cm while the other foot swings"
    step.motion = stance_frame_motion(motion[k0 : k3 + 1], s_pos, float(s_yaw))  # feet held flat later
    return None


def _heel_off(ankle_y: np.ndarray, heel_rise: float) -> int:
    """First frame after the lowest one (in the first half) where the ankle has risen `heel_rise` above it."""
    half = max(2, ankle_y.shape[0] // 2)
    low = int(np.argmin(ankle_y[:half]))
    rising = np.flatnonzero(ankle_y > ankle_y[low] + heel_rise)
    rising = rising[rising > low]
    return int(rising[0]) if rising.size else ankle_y.shape[0]


def pin_stance_foot(motion: Motion, rig: Mapping[str, str], stance: str, ankle_height: float,
                    flat: Mapping[str, tuple[np.ndarray, np.ndarray]], heel_rise: float = 0.02) -> tuple[Motion, float]:
    """Capture skate removed and feet flat: the stance ankle held where it stood at K0 until its heel rises
    (`heel_rise` m above its lowest), then rolling off from there, its foot and toe held in the foot's flat
    pose meanwhile; the swing foot eased into its flat pose (turned to its landing heading) just before K3,
    its ankle path untouched. Two-bone IK on the legs. `flat[foot]` = (foot rotation at heading 0, toe local
    rotation). The ankles at K0 and K3 and both footprint headings stay, so the measured parameters stay.
    Returns (motion, largest ankle correction in metres)."""
    legs = make_legs(motion.skeleton, rig, ankle_height, {f: quat.identity() for f in ("left", "right")},
                     motion.rotations, motion.root_positions)
    leg, swing = legs[stance], legs["right" if stance == "left" else "left"]
    grot, gpos = chain_transforms(motion.skeleton, leg.chain, motion.root_positions, motion.rotations)
    ankle, foot_rot = gpos[leg.ankle], grot[leg.ankle]
    heel_off = _heel_off(ankle[:, 1], heel_rise)
    offset = ankle[0] - ankle
    offset[heel_off:] = offset[max(heel_off - 1, 0)]
    n = motion.frame_count
    t = np.arange(n)
    fade = max(2.0, 0.05 * motion.fps)
    hold = smoothstep(1.0 - (t - heel_off) / fade)  # from K0 (the landing before ends flat) to the heel rise
    held = quat.slerp(foot_rot, np.broadcast_to(flat[stance][0], (n, 4)), hold)
    s_rot, s_pos = chain_transforms(motion.skeleton, swing.chain, motion.root_positions, motion.rotations)
    toe_dir = quat.mul_vec(s_rot[swing.ankle][-1], motion.skeleton.offsets[swing.toe])
    landing = quat.mul(quat.from_yaw(np.arctan2(toe_dir[0], toe_dir[2])), flat[swing.foot][0])
    land = smoothstep((t - (n - 1 - 2 * fade)) / (2 * fade))
    targets = {
        stance: FootTarget(ankle + offset, held, np.ones(n)),
        swing.foot: FootTarget(s_pos[swing.ankle], quat.slerp(s_rot[swing.ankle], np.broadcast_to(landing, (n, 4)), land), np.ones(n)),
    }
    rotations, _ = lock_legs(motion.skeleton, legs, motion.root_positions, motion.rotations, targets)
    for toe, goal, weight in ((leg.toe, flat[stance][1], hold), (swing.toe, flat[swing.foot][1], land)):
        rotations[:, toe] = quat.slerp(rotations[:, toe], np.broadcast_to(goal, (n, 4)), weight)  # toe tips down
    fixed = Motion(motion.skeleton, motion.fps, motion.root_positions, rotations, motion.translations)
    return fixed, float(np.linalg.norm(offset, axis=-1).max())


def flat_poses(steps: list[Step], rig: Mapping[str, str], ankle_height: float, partner: np.ndarray | None,
               heel_rise: float = 0.02) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """One flat standing pose per foot for all steps: (foot rotation at heading 0, toe local rotation),
    averaged over the accepted steps' stance feet (with the other foot's mirror images when the skeleton
    pairs up), pitched so the toe tip lies `ankle_height` below the ankle.

    Every example standing in the same pose keeps blends of them standing flat."""
    skeleton = steps[0].motion.skeleton
    legs = make_legs(skeleton, rig, ankle_height, {f: quat.identity() for f in ("left", "right")})
    poses: dict[str, list] = {"left": [], "right": []}
    for st in steps:
        m, leg = st.motion, legs[_other(st.swing_foot)]
        grot, gpos = chain_transforms(skeleton, leg.chain, m.root_positions, m.rotations)
        rot, frame = _flat_foot(m, leg, grot[leg.ankle], _heel_off(gpos[leg.ankle][:, 1], heel_rise), ankle_height)
        poses[leg.foot].append((rot, m.rotations[frame, leg.toe]))
    flip = np.array([1.0, -1.0, -1.0, 1.0])  # reflection across the YZ plane
    out = {}
    for foot in ("left", "right"):
        own = poses[foot] + ([(r * flip, q * flip) for r, q in poses[_other(foot)]] if partner is not None else [])
        if not own:
            continue
        rot, toe = _mean_quat([r for r, _ in own]), _mean_quat([q for _, q in own])
        one = Motion(skeleton, steps[0].motion.fps, np.zeros((1, 3)), quat.identity((1, skeleton.joint_count)))
        one.rotations[0, legs[foot].toe] = toe
        out[foot] = (_flat_foot(one, legs[foot], rot[None], 1, ankle_height)[0], toe)  # re-pitched after averaging
    return out


def _other(foot: str) -> str:
    return "right" if foot == "left" else "left"


def _mean_quat(qs: list[np.ndarray]) -> np.ndarray:
    q = np.stack(qs)
    q = quat.align_hemisphere(q, q[0])
    return quat.normalize(q.mean(axis=0))



def _flat_foot(motion: Motion, leg, foot_rot: np.ndarray, heel_off: int, ankle_height: float,
               heading: float = 0.0) -> tuple[np.ndarray, int]:
    """A standing foot's flat pose: its rotation where the toe tip is lowest before the heel rises, pitched
    (a few degrees at most) so the toe tip lies `ankle_height` below the ankle, on the footprint's ground,
    and turned to face exactly `heading` (its footprint's). Returns (rotation, frame it was taken from)."""
    sk = motion.skeleton
    tip_end = sk.end_sites.get(leg.toe, np.zeros(3))
    local_tip = sk.offsets[leg.toe] + quat.mul_vec(motion.rotations[:, leg.toe], tip_end)  # in the foot's frame
    n = max(heel_off, 1)
    below = quat.mul_vec(foot_rot[:n], local_tip[:n])[:, 1]
    f = int(np.argmin(below))
    rot, tip = foot_rot[f], local_tip[f]
    forward = quat.mul_vec(rot, tip)
    axis = quat.cross(np.array([0.0, 1.0, 0.0]), forward)
    if np.linalg.norm(axis) < 1e-9:
        return rot, f  # no sideways axis to pitch about
    axis = axis / np.linalg.norm(axis)
    angles = np.radians(np.linspace(-8.0, 8.0, 321))
    pitched = quat.mul(quat.from_axis_angle(axis, angles), rot)
    drop = -quat.mul_vec(pitched, tip)[:, 1]
    best = pitched[int(np.argmin(np.abs(drop - ankle_height)))]
    # Heading exactly the footprint's, so every example stands alike and the measure does not move.
    toe = quat.mul_vec(best, sk.offsets[leg.toe])
    return quat.mul(quat.from_yaw(heading - np.arctan2(toe[0], toe[2])), best), f


def merge_near_duplicates(steps: list[Step], tolerance: np.ndarray = np.array([0.03, 0.02, 0.02, 3.0])) -> list[Step]:
    """Accepted steps with one survivor per group of same-foot steps whose parameters all lie within
    `tolerance` (forward, lateral, rise m; turn deg) of it; the others get `merged_into`."""
    kept: list[Step] = []
    for st in steps:
        if st.reason is not None:
            continue
        twin = next((k for k in kept if k.swing_foot == st.swing_foot and np.all(np.abs(k.params - st.params) <= tolerance)), None)
        if twin is None:
            kept.append(st)
        else:
            st.merged_into = twin.name
    return kept


def ankle_height_from_contacts(points: Mapping[str, tuple[np.ndarray, np.ndarray]], contacts: Mapping[str, FootContacts]) -> float | None:
    """Median over contacts of the ankle's height above the toe tip when the foot stands flat (the frame,
    early in the contact, where the toe tip is lowest)."""
    values = []
    for foot, c in contacts.items():
        ankle, tip = points[foot]
        for a, b in c.intervals:
            if b - a < 8:
                continue
            end = a + max(1, int(0.6 * (b - a)))
            f = a + int(np.argmin(tip[a:end, 1]))
            values.append(ankle[f, 1] - min(ankle[f, 1], tip[f, 1]))
    if not values:
        return None
    return float(np.median(values))
