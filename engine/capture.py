"""Captured clips made ready for import: rig roles recognised from joint names (or given), metres, clean ends."""

# Knows CMU MotionBuilder (LeftUpLeg/LeftLeg/LeftFoot/LeftToeBase), CMU 3ds Max (LeftHip/LeftKnee/LeftAnkle/
# LeftToe), DAZ-style (lThigh/lShin/lFoot) and lower-case variants, Mixamo's `mixamorig:` prefix, `_l`/`.L`
# suffixes, 3ds Max Biped (`Bip01 L Thigh`), HumanIK (`Character1_LeftFoot`).

from __future__ import annotations

import re
from collections.abc import Mapping

import numpy as np

from . import quat
from .gait import FEET, ROLES, rig_indices
from .motion import Motion
from .skeleton import Skeleton
from .text import quoted
from .units import guess_unit, rest_positions


class CaptureError(ValueError):
    """Capture that cannot be imported; the message says why, `field` which input it is about (None: the clips)."""

    def __init__(self, message: str, field: str | None = None):
        super().__init__(message)
        self.field = field


# Leg parts and the names conventions give them, best first (compared after dropping side, case, separators).
PART_NAMES = {
    "hip": ("upleg", "thigh", "upperleg", "hip", "femur"),
    "knee": ("leg", "knee", "shin", "calf", "lowerleg", "loleg", "tibia"),
    "ankle": ("foot", "ankle"),
    "toe": ("toebase", "toe", "toes", "ball", "toe0"),
}
SIDE_WORDS = {"left": ("left", "l"), "right": ("right", "r")}
NAMESPACE = re.compile(r"^.*[:|]")  # mixamorig:LeftFoot, Armature|LeftFoot
PREFIX = re.compile(r"^(mixamorig\d*|bip0*1|character\d*|def)(?=[a-z])")  # Mixamo, 3ds Max Biped, HumanIK, Rigify
LEG_RANGE_M = (0.3, 1.6)  # hip to ground of anyone from a toddler to a tall adult
SMOOTH_HZ = 10.0  # default low-pass cutoff of imported capture (low_pass)
MIN_SMOOTH_HZ = 2.0  # a lower cutoff takes the stride itself out (walking turns its joints at 1-6 Hz)
MAX_SMOOTH_HZ = 1000.0  # above any capture's Nyquist rate: a higher cutoff is a mistake, not a choice
LOW_PASS_ORDER = 2  # Butterworth order (each way: 4 with the backward pass)
CARRIER_SHARE = 1e-3  # a joint whose translation ranges over less than this share of the body's does not carry it


def compact(name: str) -> str:
    """A joint name without namespace, known rig prefixes, case and separators: 'mixamorig:Left_Foot' -> 'leftfoot'."""
    return PREFIX.sub("", re.sub(r"[^a-z0-9]", "", NAMESPACE.sub("", name).lower()))


def name_forms(side: str, part: str) -> set[str]:
    """Compact names a joint of this side and part can have: leftfoot, lfoot, footleft, footl."""
    out = set()
    for word in SIDE_WORDS[side]:
        out |= {word + part, part + word}
    return out


def recognise_rig(skeleton: Skeleton, mapping: Mapping[str, str] | None = None) -> dict[str, str]:
    """Role -> joint name for every gait role; entries of `mapping` win. Toe roles may stay missing
    (see `with_toe_joints`). Raises CaptureError naming the roles it could not find."""
    mapping = dict(mapping or {})
    unknown = sorted(set(mapping) - set(ROLES))
    if unknown:
        raise CaptureError(f"mapping has unknown role(s) {unknown}; roles are {list(ROLES)}", field="mapping")
    for role, joint in mapping.items():
        if not isinstance(joint, str) or joint not in skeleton.names:
            raise CaptureError(f"mapping gives joint {joint!r} for role {role!r}, but the skeleton has no such joint",
                               field="mapping")
    by_compact: dict[str, int] = {}
    for j, n in enumerate(skeleton.names):
        by_compact.setdefault(compact(n), j)
    rig: dict[str, str] = {}
    for foot in FEET:
        for part, words in PART_NAMES.items():
            role = f"{foot}_{part}"
            if role in mapping:
                rig[role] = mapping[role]
                continue
            for w in words:
                hit = next((by_compact[f] for f in sorted(name_forms(foot, w)) if f in by_compact), None)
                if hit is not None:
                    rig[role] = skeleton.names[hit]
                    break
    missing = [r for r in ROLES if r != "hips" and not r.endswith("_toe") and r not in rig]
    if missing:
        raise CaptureError(
            f"cannot recognise the rig: no joint found for {', '.join(missing)} (looked for names such as "
            "LeftUpLeg/LeftLeg/LeftFoot, LeftHip/LeftKnee/LeftAnkle, lThigh/lShin/lFoot, mixamorig:LeftFoot); "
            f"joints are {list(skeleton.names)[:40]}; pass a mapping of roles to joint names, e.g. "
            '{"left_hip": "...", "left_knee": "...", "left_ankle": "...", "left_toe": "...", "right_hip": ...}'
        )
    for foot in FEET:
        roles = [f"{foot}_{p}" for p in ("hip", "knee", "ankle")]
        chain = [skeleton.index(rig[r]) for r in roles]
        # two-bone leg IK needs each the parent of the next (a thigh-twist joint between them has no place)
        if not (skeleton.parents[chain[1]] == chain[0] and skeleton.parents[chain[2]] == chain[1]):
            raise CaptureError(
                f"the {foot} leg joints {[skeleton.names[j] for j in chain]} are not a chain hip -> knee -> ankle, "
                f"each the parent of the next", field="mapping" if any(r in mapping for r in roles) else None)
        toe = rig.get(f"{foot}_toe")
        if toe is not None and (toe == rig[f"{foot}_ankle"] or chain[2] not in skeleton.chain(skeleton.index(toe))):
            raise CaptureError(f"{foot}_toe joint {toe!r} is not below the {foot} ankle {rig[f'{foot}_ankle']!r}",
                               field="mapping" if f"{foot}_toe" in mapping else None)
    if "hips" in mapping:
        hips, legs = skeleton.index(mapping["hips"]), [skeleton.index(rig[f"{f}_hip"]) for f in FEET]
        if any(hips == j or hips not in skeleton.chain(j) for j in legs):  # the pelvis carries both legs
            raise CaptureError(f"hips joint {mapping['hips']!r} is not above both hip joints "
                               f"({rig['left_hip']!r}, {rig['right_hip']!r}): the pelvis is where the two legs meet",
                               field="mapping")
        rig["hips"] = mapping["hips"]
    else:  # the pelvis is where the two legs meet
        left, right = (skeleton.chain(skeleton.index(rig[f"{f}_hip"])) for f in FEET)
        common = [j for j in left if j in right]
        rig["hips"] = skeleton.names[common[-1] if common else 0]
    return {r: rig[r] for r in ROLES if r in rig}


def body_rooted(motion: Motion) -> tuple[Motion, list[str]]:
    """The motion rooted at the joint that carries the body: a root that does not (an exporter's "World", "Armature"
    or "Reference", still or all but still) is folded into its one child, as often as it takes. Returns (motion,
    notes); a root that does not carry the body and has other children besides is a CaptureError.

    A blend moves the body by its root alone: under a still root the hips' own translation was lost, and the walks of
    such a library went with the hips on the floor. (Folding is exact: the child's pose composed with the root's.)"""
    notes = []
    while not (carries := _carriers(motion))[0] and carries.any():
        sk = motion.skeleton
        if sk.children(0) != [1]:
            others = [sk.names[j] for j in sk.children(0)]
            raise CaptureError(f"the body moves by joint {quoted(sk.names[int(np.argmax(carries))])}, under the root "
                               f"{quoted(sk.names[0])}, which does not move it and has more than one child "
                               f"({', '.join(quoted(n) for n in others)}): export the body with its own root")
        r0, t = motion.rotations[:, 0], motion.translations
        root = motion.root_positions + quat.mul_vec(r0, t[:, 1])
        rot = np.concatenate([quat.mul(r0, motion.rotations[:, 1])[:, None], motion.rotations[:, 2:]], axis=1)
        offsets = np.concatenate([root[:1], sk.offsets[2:]])
        new = Skeleton(sk.names[1:], np.concatenate([[-1], sk.parents[2:] - 1]), offsets, sk.channels[1:],
                       {j - 1: o for j, o in sk.end_sites.items() if j > 0})
        trans = np.concatenate([root[:, None], t[:, 2:]], axis=1)
        moving = bool(np.any(np.ptp(trans[:, 1:], axis=0) > 0.0))
        notes.append(f"the root joint {quoted(sk.names[0])} does not carry the body: folded into its one child "
                     f"{quoted(sk.names[1])}")
        motion = Motion(new, motion.fps, root, rot, trans if moving else None)
    return motion, notes


def _carriers(motion: Motion) -> np.ndarray:
    """Which joints (J,) carry the body: those whose translation ranges over more than CARRIER_SHARE of the most any
    joint's does (the root's is its root position; without per-joint translations, the root alone)."""
    ranges = np.zeros(motion.skeleton.joint_count)
    ranges[0] = np.ptp(motion.root_positions, axis=0).max()
    if motion.translations is not None:
        ranges[1:] = np.ptp(motion.translations[:, 1:], axis=0).max(axis=-1)
    return ranges > CARRIER_SHARE * ranges.max() if ranges.max() > 0.0 else ranges > 0.0


def with_toe_tips(motion: Motion, rig: Mapping[str, str], feet=FEET) -> tuple[Motion, list[str]]:
    """The motion with each toe joint's tip as its end site: a toe whose one child is a leaf joint (an exporter's
    "Toe_End") has that child folded into its end site; a toe with neither is noted, its tip taken at the joint.
    Returns (motion, notes). (The tip was the toe joint itself: the feet stood on their toe joints, 1.3 cm low.)"""
    notes = []
    for foot in feet:
        sk = motion.skeleton
        toe = sk.index(rig[f"{foot}_toe"])
        if toe in sk.end_sites:
            continue
        children = sk.children(toe)
        if len(children) != 1 or sk.children(children[0]):
            notes.append(f"the {foot} toe {quoted(sk.names[toe])} has no end site"
                         + (" and more than one joint under it" if children else "")
                         + ": the foot is taken to end at the toe joint (export its End Site for the sole's full length)")
            continue
        leaf = children[0]
        tip = sk.offsets[leaf] + sk.end_sites.get(leaf, np.zeros(3))  # (a leaf's own rotation is the toe's end)
        keep = [j for j in range(sk.joint_count) if j != leaf]
        index = {j: i for i, j in enumerate(keep)}
        ends = {index[j]: o for j, o in sk.end_sites.items() if j != leaf}
        ends[index[toe]] = tip
        new = Skeleton([sk.names[j] for j in keep], [-1 if sk.parents[j] < 0 else index[int(sk.parents[j])] for j in keep],
                       sk.offsets[keep], [sk.channels[j] for j in keep], ends)
        trans = None if motion.translations is None else motion.translations[:, keep]
        motion = Motion(new, motion.fps, motion.root_positions, motion.rotations[:, keep], trans)
        notes.append(f"the {foot} toe's one joint {quoted(sk.names[leaf])} is taken as its end site")
    return motion, notes


def with_toe_joints(motion: Motion, rig: Mapping[str, str]) -> tuple[Motion, dict[str, str], list[str]]:
    """Add a fixed toe joint at the ankle's end site for a foot whose rig has no toe (DAZ-style feet), and give
    every toe its tip (with_toe_tips).

    The footprint's heading needs a point ahead of the ankle. Returns (motion, full rig, notes).
    """
    rig = dict(rig)
    own_toes = [foot for foot in FEET if f"{foot}_toe" in rig]  # (a toe added here ends where the ankle's end site was)
    sk = motion.skeleton
    names, parents, offsets = list(sk.names), list(sk.parents), list(sk.offsets)
    channels, ends = list(sk.channels), dict(sk.end_sites)
    notes = []
    for foot in FEET:
        if f"{foot}_toe" in rig:
            continue
        ankle = sk.index(rig[f"{foot}_ankle"])
        if ankle not in ends:
            raise CaptureError(
                f"the {foot} foot {sk.names[ankle]!r} has no toe joint and no end site: "
                f"pass a mapping with {foot}_toe"
            )
        name = f"{sk.names[ankle]}_toe"
        names.append(name)
        parents.append(ankle)
        offsets.append(ends.pop(ankle))
        channels.append(("Zrotation", "Xrotation", "Yrotation"))
        rig[f"{foot}_toe"] = name
        notes.append(f"{foot} foot has no toe joint: added {name!r} at the end site of {sk.names[ankle]!r}")
    if notes:
        new = Skeleton(names, parents, offsets, channels, ends)
        added = len(names) - sk.joint_count
        rot = np.concatenate([motion.rotations, quat.identity((motion.frame_count, added))], axis=1)
        trans = None
        if motion.translations is not None:
            trans = np.concatenate([motion.translations, np.broadcast_to(new.offsets[sk.joint_count:],
                                                                         (motion.frame_count, added, 3))], axis=1)
        motion = Motion(new, motion.fps, motion.root_positions, rot, trans)
    motion, tip_notes = with_toe_tips(motion, rig, own_toes)
    return motion, {r: rig[r] for r in ROLES}, notes + tip_notes


def up_problem(skeleton: Skeleton, positions: np.ndarray, rig: Mapping[str, str]) -> str | None:
    """Why the legs do not hang down (-Y, hip to ankle, in most frames of global `positions` (F, J, 3)), if they do
    not: a Z-up or lying export was refused as "no heel strikes found", the feet never lifting off a floor they lay
    across."""
    joint = rig_indices(skeleton, rig, [f"{f}_{part}" for f in FEET for part in ("hip", "ankle")])
    down = sum(positions[:, joint[f"{f}_ankle"]] - positions[:, joint[f"{f}_hip"]] for f in FEET)
    down = down / np.maximum(np.linalg.norm(down, axis=-1, keepdims=True), 1e-12)
    if np.mean(down[:, 1] < -0.5) >= 0.5:
        return None
    axis = np.median(down, axis=0)
    k = int(np.argmax(np.abs(axis)))
    way = f"{'+-'[int(axis[k] < 0)]}{'XYZ'[k]}"
    return (f"its legs point along {way} from hip to ankle, not down (-Y): Stopy reads +Y up; export the clip "
            f"Y-up (a Z-up file, or one whose body lies down, cannot be cut into steps)")


def sides_problem(skeleton: Skeleton, positions: np.ndarray, rig: Mapping[str, str]) -> str | None:
    """Why the rig's left leg is not on the body's left, if it is not: +Y up, facing as the toes point, the left
    hip lies on the left (+X facing +Z) in most frames of global `positions` (F, J, 3). A mapping that swaps the
    legs or a mirrored (left-handed) export walked with the legs crossed, each foot on the other's footprints."""
    joint = rig_indices(skeleton, rig, [f"{f}_{part}" for f in FEET for part in ("hip", "ankle", "toe")])
    ahead = sum(positions[:, joint[f"{f}_toe"]] - positions[:, joint[f"{f}_ankle"]] for f in FEET)
    left = quat.cross(np.array([0.0, 1.0, 0.0]), ahead)  # (up x ahead: +X when facing +Z)
    across = quat.dot(positions[:, joint["left_hip"]] - positions[:, joint["right_hip"]], left)
    if np.mean(across > 0.0) >= 0.5:
        return None
    return (f"its left leg ({rig['left_hip']}) is on the body's right, as the toes point, in {np.mean(across <= 0.0):.0%} "
            f"of the frames: the mapping swaps left and right, or the file is mirrored (a left-handed export); map "
            f"the left roles to the joints on the body's left")


def proportions_problem(skeleton: Skeleton, rig: Mapping[str, str]) -> str | None:
    """Why the rest pose is no person's, if it is not: hip joints farther apart than a leg (thigh and shin) is long
    (an offset typed wrong, a leg 1e6 units to the side: its import found "no foot ever stands still")."""
    pos, _ = rest_positions(skeleton)
    hip, knee, ankle = ([skeleton.index(rig[f"{f}_{part}"]) for f in FEET] for part in ("hip", "knee", "ankle"))
    width = float(np.linalg.norm(pos[hip[0]] - pos[hip[1]]))
    leg = float(np.max(np.linalg.norm(pos[knee] - pos[hip], axis=-1) + np.linalg.norm(pos[ankle] - pos[knee], axis=-1)))
    if leg > 0 and width > leg:
        return (f"the hip joints {rig['left_hip']!r} and {rig['right_hip']!r} are {width:.4g} units apart and the legs "
                f"{leg:.4g} long: no person's proportions; check the skeleton's offsets")
    return None


def scaled_motion(motion: Motion, scale: float) -> Motion:
    """The same motion with every length multiplied by `scale`."""
    trans = None if motion.translations is None else motion.translations * scale
    return Motion(motion.skeleton.scaled(scale), motion.fps, motion.root_positions * scale, motion.rotations, trans)


def unit_scale(skeleton: Skeleton, scale: float | None) -> tuple[float, str]:
    """Metres per file unit: the given one, or guessed from the leg length; with a sentence saying which."""
    guess = guess_unit(skeleton)
    if scale is None:
        leg = guess.leg_length * guess.scale_to_m
        if guess.leg_length > 0 and not LEG_RANGE_M[0] <= leg <= LEG_RANGE_M[1]:
            raise CaptureError(  # the nearest unit leaves them far from anyone's: the rest pose is not a person
                f"the legs are {guess.leg_length:.4g} units long, {leg:.3g} m even in {guess.unit_name}, the unit that "
                f"comes nearest a person's ({LEG_RANGE_M[0]}-{LEG_RANGE_M[1]} m): check the skeleton's offsets")
        return guess.scale_to_m, guess.message
    if not (isinstance(scale, (int, float)) and np.isfinite(scale) and scale > 0):
        raise CaptureError(f"scale must be a positive number of metres per file unit, got {scale!r}", field="scale")
    leg = guess.leg_length * scale
    if guess.leg_length > 0 and not LEG_RANGE_M[0] <= leg <= LEG_RANGE_M[1]:
        raise CaptureError(
            f"with scale {scale:g} m per unit the legs are {leg:.3g} m long, not a person's "
            f"({LEG_RANGE_M[0]}-{LEG_RANGE_M[1]} m); the leg length guess says {guess.scale_to_m:g} ({guess.unit_name})",
            field="scale")
    return float(scale), f"scale {scale:g} m per unit as given (legs {leg:.2f} m)"


def trim_glitches(motion: Motion, factor: float = 3.0, min_speed: float = 5.0, edge_s: float = 0.1) -> tuple[Motion, int, int]:
    """Drop frames at either end that jump (a rest pose or a tracking glitch before the take starts).

    A jump is a frame-to-frame joint speed above `min_speed` m/s and `factor` times the clip's median.
    Returns (trimmed motion, frames dropped at the start, frames dropped at the end).
    """
    if motion.frame_count < 4:
        return motion, 0, 0
    g = motion.global_positions()
    jump = np.linalg.norm(np.diff(g, axis=0), axis=-1).max(axis=1) * motion.fps  # (F-1,)
    bad = jump > max(min_speed, factor * float(np.median(jump)))
    edge = max(1, int(round(edge_s * motion.fps)))
    head = np.flatnonzero(bad[:edge])
    tail = np.flatnonzero(bad[::-1][:edge])
    start = int(head[-1]) + 1 if head.size else 0
    drop_end = int(tail[-1]) + 1 if tail.size else 0
    return motion[start : motion.frame_count - drop_end], start, drop_end


def smooth_hz_problem(value) -> str | None:
    """Why `value` is no low-pass cutoff for import (None when it is one: 0 or None keep the capture as is)."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
        return f"smooth_hz must be a frequency in Hz (0 to keep the capture as it is), got {value!r}"
    if value > MAX_SMOOTH_HZ:
        return f"smooth_hz {value:g} Hz is above any capture's frame rate: give at most {MAX_SMOOTH_HZ:g} Hz (0: as captured)"
    if 0 < value < MIN_SMOOTH_HZ:
        return (f"smooth_hz {value:g} Hz would take the stride itself out: give 0 (as captured) or at least "
                f"{MIN_SMOOTH_HZ:g} Hz")
    return None


def low_pass(motion: Motion, cutoff_hz: float) -> Motion:
    """The motion through a zero-phase low-pass (2nd-order Butterworth, run forward and back) at `cutoff_hz`:
    root positions, joint translations and the components of the joint rotations (made continuous first,
    renormalised after). Marker jitter lies above ~10 Hz, walking itself below ~6 Hz. Returned unchanged
    when the cutoff is not below 0.45 x the frame rate or the clip is too short to filter."""
    from scipy.signal import butter, sosfiltfilt

    if not cutoff_hz or cutoff_hz >= 0.45 * motion.fps or motion.frame_count <= 3 * LOW_PASS_ORDER + 3:
        return motion
    sos = butter(LOW_PASS_ORDER, cutoff_hz, fs=motion.fps, output="sos")
    rot = sosfiltfilt(sos, quat.unroll(motion.rotations, axis=0), axis=0)
    trans = None if motion.translations is None else sosfiltfilt(sos, motion.translations, axis=0)
    return Motion(motion.skeleton, motion.fps, sosfiltfilt(sos, motion.root_positions, axis=0), quat.normalize(rot), trans)


def partner_map(skeleton: Skeleton, rig: Mapping[str, str]) -> np.ndarray | None:
    """For each joint its left/right partner (itself on the midline): Library's name rules, plus the
    conventions recognised here (lFoot/rFoot, foot_l/foot_r, ...). None when the legs do not pair up."""
    from .library import mirror_joint_map

    out = mirror_joint_map(skeleton.names)
    by_compact = {compact(n): j for j, n in enumerate(skeleton.names)}
    for j, n in enumerate(skeleton.names):
        if out[j] != j:
            continue
        c = compact(n)
        for a, b in (("left", "right"), ("right", "left"), ("l", "r"), ("r", "l")):
            for other in ((b + c[len(a):]) if c.startswith(a) else None, (c[: -len(a)] + b) if c.endswith(a) else None):
                if other and other != c and other in by_compact:
                    out[j] = by_compact[other]
                    break
            if out[j] != j:
                break
    index = skeleton.index
    legs_pair = all(out[index(rig[f"left_{p}"])] == index(rig[f"right_{p}"]) for p in ("hip", "knee", "ankle", "toe"))
    symmetric = bool(np.all(out[out] == np.arange(len(out))))
    return out if legs_pair and symmetric else None


STILL_TRANSLATION_M = 1e-4  # position channels of a joint that vary less than this over a clip hold a bone's length


def symmetric_motion(motion: Motion, partner: np.ndarray) -> tuple[Motion, float]:
    """The motion on a left/right symmetric skeleton (partner bones averaged, midline joints centred).

    Mirroring a step onto the other foot is exact only on a symmetric rest pose; captured skeletons
    differ by a centimetre or so between sides. Returns (motion, largest offset change in metres).
    """
    sk = motion.skeleton
    flip = np.array([-1.0, 1.0, 1.0])
    # a joint whose position channels hold still (exporters that write them on every joint) is a bone like any
    # other: its length is what the channels say (kept as captured, they were not averaged, and its mirror
    # images stood 6 mm lower)
    still = [j for j in range(1, sk.joint_count) if sk.has_position_channels(j) and motion.translations is not None
             and np.ptp(motion.translations[:, j], axis=0).max() <= STILL_TRANSLATION_M]
    bones = sk.offsets.copy()
    if still:
        bones[still] = motion.translations[0, still]
    offsets = 0.5 * (bones + bones[partner] * flip)
    ends = {}
    for j, o in sk.end_sites.items():
        p = int(partner[j])
        ends[j] = 0.5 * (o + sk.end_sites.get(p, o * flip) * flip)
    offsets[0] = sk.offsets[0]  # the root's rest offset is replaced by its position channels anyway
    change = float(np.abs(offsets - bones).max()) if sk.joint_count else 0.0
    new = Skeleton(sk.names, sk.parents, offsets, sk.channels, ends)
    trans = None
    if motion.translations is not None:
        trans = motion.translations.copy()
        moving = [j for j in range(1, sk.joint_count) if not sk.has_position_channels(j)] + still
        trans[:, moving] = offsets[moving]
    return Motion(new, motion.fps, motion.root_positions, motion.rotations, trans), change
