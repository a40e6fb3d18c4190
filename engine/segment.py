"""Captured walking cut into steps (heel strike to heel strike): keytimes, parameters, steadiness checks,
each step normalised into its stance frame; near-duplicates merged.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from . import quat
from .contacts import FootContacts
from .footlock import FootTarget, chain_transforms, lock_legs, make_legs
from .gait import STEP_PARAMETERS, footprint, measure_step, rig_indices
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

    @property
    def name(self) -> str:
        return f"{self.clip}@{int(self.frames[0])}-{int(self.frames[-1])}"

    def describe(self) -> dict:
        return {
            "name": self.name,
            "swing_foot": self.swing_foot,
            "frames": [round(float(f), 2) for f in self.frames],
            "params": dict(zip(STEP_PARAMETERS, [round(float(p), 4) for p in self.params])),
            **({"reason": self.reason} if self.reason else {}),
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
    steps = []
    for (k0, h0, stance), (k3, h3, swing) in zip(strikes[:-1], strikes[1:]):
        # A settled frame stays before the other foot's toe-off, so both feet stand at K0 and at K3.
        k0 = _before_lift(k0, h0, contacts[swing].toe_offs)
        k3 = _before_lift(k3, h3, contacts[stance].toe_offs)
        frames = np.array([k0, np.nan, np.nan, k3], dtype=float)
        step = Step(clip, swing, frames + frame_offset, (frames - k0) / fps, np.full(4, np.nan))
        steps.append(step)
        if k3 - k0 <= 0.05 * fps:
            step.reason = "both feet land together (a jump)"
            continue
        if swing == stance:
            step.reason = f"the {swing} foot lands twice in a row (hop or shuffle of the other foot)"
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
        return f"both feet are off the ground for {flight} frames (a hop or a run)"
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
    step.motion, step.skate = pin_stance_foot(stance_frame_motion(motion[k0 : k3 + 1], s_pos, float(s_yaw)),
                                              rig, stance, ankle_height)
    return None


def pin_stance_foot(motion: Motion, rig: Mapping[str, str], stance: str, ankle_height: float,
                    heel_rise: float = 0.02) -> tuple[Motion, float]:
    """Capture skate removed: the stance ankle held where it stood at K0 until its heel rises (`heel_rise` m
    above its lowest), then rolling off from there; by two-bone IK on the stance leg, the foot's own
    rotation kept. K0 and the swing foot are untouched, so the step's measured parameters stay the same.
    Returns (motion, largest correction in metres)."""
    legs = make_legs(motion.skeleton, rig, ankle_height, {f: quat.identity() for f in ("left", "right")},
                     motion.rotations, motion.root_positions)
    leg = legs[stance]
    grot, gpos = chain_transforms(motion.skeleton, leg.chain, motion.root_positions, motion.rotations)
    ankle, foot_rot = gpos[leg.ankle], grot[leg.ankle]
    half = max(2, motion.frame_count // 2)
    rising = np.flatnonzero(ankle[:, 1] > ankle[:half, 1].min() + heel_rise)
    rising = rising[rising > int(np.argmin(ankle[:half, 1]))]
    heel_off = int(rising[0]) if rising.size else motion.frame_count
    offset = ankle[0] - ankle
    offset[heel_off:] = offset[max(heel_off - 1, 0)]
    target = FootTarget(ankle + offset, foot_rot, np.ones(motion.frame_count))
    rotations, _ = lock_legs(motion.skeleton, {stance: leg}, motion.root_positions, motion.rotations, {stance: target})
    fixed = Motion(motion.skeleton, motion.fps, motion.root_positions, rotations, motion.translations)
    return fixed, float(np.linalg.norm(offset, axis=-1).max())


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
    """Median height of the ankle above the foot's lowest point (toe tip) in the middle half of each contact."""
    values = []
    for foot, c in contacts.items():
        ankle, tip = points[foot]
        for a, b in c.intervals:
            q = (b - a) // 4
            if b - a < 8:
                continue
            sl = slice(a + q, b - q + 1)
            values.append(ankle[sl, 1] - np.minimum(ankle[sl, 1], tip[sl, 1]))
    if not values:
        return None
    return float(np.median(np.concatenate(values)))
