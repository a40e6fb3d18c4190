"""Quality of a synthesised walk, measured on its output frames: footprint error, foot skate, join smoothness,
unreachable targets and terrain penetration."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from . import quat
from .feet import slope_tilt, sole_points, standing_ankle
from .footlock import Leg, foot_points, legs_transforms
from .footsteps import Footstep
from .gait import FEET
from .gait import wrap_angle as gait_wrap
from .motion import Motion
from .terrain import Terrain

# A foot's flat frames: it stands on the footprint and its heel-to-toe line is within engine.walk.FLAT_PITCH_DEG
# of flat. Horizontal error: the ankle's ground point against the footprint (for a footprint never stood on flat,
# the last one, where the ankle comes down as the foot rolls flat about its heel); vertical: the lowest contact
# point (heel, toe joint, toe tip) above the footprint's plane (level, or the slope its foot stands on, see
# Footstep.slope); skate: the ankle's largest distance from where it was at the first flat frame.

PHASES = ("swing", "stance", "roll-off", "landing")  # what a foot does in a frame
UNREACHABLE_M = 0.001  # a locked ankle missing its target by more than this is reported


def _stats(values: np.ndarray) -> tuple[float | None, float | None]:
    if values.size == 0:
        return None, None
    return float(np.max(values)), float(np.mean(values))


def walk_metrics(motion: Motion, footsteps: Sequence[Footstep], steps: Sequence[dict], legs: dict[str, Leg],
                 frame_info: Sequence[dict], *, foot_locking: bool, terrain: Terrain | None = None) -> dict:
    """Quality measured on the output frames themselves (forward kinematics of `motion`): `footsteps` walked,
    `steps` (each with its `start_frame`), the rig's `legs`, and `frame_info`: the bookkeeping of the frames'
    synthesis, batch by batch (per foot: the footstep it stands on, flat or not, its lock weight, its phase and
    how far the lock missed)."""
    n = motion.frame_count
    if n == 0:
        return {"frame_count": 0}
    info = {key: {f: np.concatenate([i[key][f] for i in frame_info]) for f in FEET}
            for key in ("on", "flat", "weight", "missing", "phase")}
    info["footstep"] = np.concatenate([i["footstep"] for i in frame_info])
    fk = legs_transforms(motion.skeleton, legs, motion.root_positions, motion.rotations)
    feet = {foot: foot_points(motion.skeleton, leg, motion.root_positions, motion.rotations, fk[foot])
            for foot, leg in legs.items()}  # ankle (F, 3), foot rotation (F, 4), contact points (F, P, 3)
    per_footstep, h, v = footprint_errors(motion, footsteps, legs, feet, info["on"], info["flat"])
    skates = [e["skate_m"] for e in per_footstep if "skate_m" in e]
    yaws = [e["yaw_max_deg"] for e in per_footstep if "yaw_max_deg" in e]
    join_max, inside_max = join_speeds(motion, [step["start_frame"] for step in steps[1:]])
    h_max, h_mean = _stats(h)
    v_max, v_mean = _stats(v)
    metrics = {
        "frame_count": int(n),
        "duration_s": float((n - 1) / motion.fps),
        "foot_locking": foot_locking,
        "footprint_horizontal_max_m": h_max,
        "footprint_horizontal_mean_m": h_mean,
        "footprint_vertical_max_m": v_max,
        "footprint_vertical_mean_m": v_mean,
        "foot_skate_max_m": max(skates) if skates else None,
        "footprint_yaw_max_deg": max(yaws) if yaws else None,
        "join_angular_speed_max_deg_s": join_max,
        "inside_angular_speed_max_deg_s": inside_max,
        "join_to_inside_ratio": join_max / inside_max if inside_max > 0 else None,
        "unreachable": unreachable_targets(info["footstep"], info["missing"], info["weight"], info["phase"]),
        "footprints": per_footstep,
    }
    if terrain is not None:
        metrics.update(terrain_penetration(motion, legs, feet, info["phase"], terrain))
    return metrics


def footprint_errors(motion: Motion, footsteps: Sequence[Footstep], legs: dict[str, Leg], feet: dict, on: dict,
                     flat: dict) -> tuple[list[dict], np.ndarray, np.ndarray]:
    """Per footstep, over its flat frames (or, without any, the frames standing on it): horizontal and vertical
    error, skate and yaw error; and every such frame's horizontal error (F',) and every flat frame's vertical (F'',).
    `feet`: per foot its ankle, rotation and contact points per frame; `on`, `flat`: per foot and frame the
    footstep it stands on (-1: none) and whether it stands flat."""
    count = len(footsteps)
    fs_pos = np.array([fs.position for fs in footsteps]).reshape(-1, 3)
    fs_yaw = np.array([fs.yaw for fs in footsteps])
    fs_slope = np.array([fs.slope for fs in footsteps]).reshape(-1, 2)
    stats: dict[str, dict] = {}
    all_h, all_v = [], []
    for foot in FEET:
        (ankle, foot_rot, pts), o = feet[foot], on[foot]
        valid = (o >= 0) & (o < count)
        flat_sel = valid & flat[foot]
        flat_count = np.bincount(o[flat_sel], minlength=count)
        use = flat_sel | (valid & (flat_count[np.where(valid, o, 0)] == 0))
        frames = np.flatnonzero(use)
        g = o[frames]
        order = np.argsort(g, kind="stable")
        frames, g = frames[order], g[order]
        groups, first = np.unique(g, return_index=True)
        a = ankle[frames]
        h = np.hypot(a[:, 0] - fs_pos[g, 0], a[:, 2] - fs_pos[g, 2])
        # A footprint never stood on flat (the last one: its heel strike) is where the ankle comes to stand
        # once the foot rolls flat about its heel.
        rolling = np.flatnonzero(flat_count[g] == 0)
        if len(rolling):
            fr = frames[rolling]
            sl = fs_slope[g[rolling]]
            leg = legs[foot]
            stand = standing_ankle(leg, motion.skeleton, foot_rot[fr], motion.rotations[fr, leg.toe],
                                   slope=sl if np.any(sl != 0.0) else None)
            off = a[rolling] - stand - fs_pos[g[rolling]]
            h[rolling] = np.hypot(off[:, 0], off[:, 2])
        # the sole's lowest contact point (heel, toe joint, toe tip) above the footprint's plane
        candidates = pts[frames]
        above = candidates[..., 1] - fs_pos[g, None, 1]
        if np.any(fs_slope[g] != 0.0):
            sl = fs_slope[g, None, :]
            above = above - sl[..., 0] * (candidates[..., 0] - fs_pos[g, None, 0]) - sl[..., 1] * (candidates[..., 2] - fs_pos[g, None, 2])
        v = np.abs(above.min(axis=1))
        drift = a - a[first][np.searchsorted(groups, g)]
        skate = np.sqrt(np.einsum("fk,fk->f", drift, drift))
        heading = pts[frames, 1] - a  # ankle -> toe joint, as engine.gait.footprint measures yaw ...
        tilted = np.flatnonzero(np.any(fs_slope[g] != 0.0, axis=1))
        if len(tilted):  # ... before its foot was tilted onto a slope about the ankle (on a cross-slope the tilt
            # swings the toe joint sideways, the sole keeping its heading: that read as up to 10 deg of yaw)
            tilt = slope_tilt(fs_slope[g[tilted]])
            heading[tilted] = quat.mul_vec(quat.inv(tilt), heading[tilted])
        turn = np.abs(np.degrees(gait_wrap(np.arctan2(heading[:, 0], heading[:, 2]) - fs_yaw[g])))
        sizes = np.diff(np.append(first, len(g)))
        reduce = {}
        if len(g):
            reduce = {
                "h_max": np.maximum.reduceat(h, first), "h_mean": np.add.reduceat(h, first) / sizes,
                "v_max": np.maximum.reduceat(v, first), "v_mean": np.add.reduceat(v, first) / sizes,
                "skate": np.maximum.reduceat(skate, first), "yaw": np.maximum.reduceat(turn, first),
            }
        stats[foot] = {"flat_count": flat_count, "groups": {int(k): i for i, k in enumerate(groups)}, **reduce}
        all_h.append(h)
        flat_frames = flat_count[g] > 0
        all_v.append(v[flat_frames])
    per_footstep = []
    for fs in footsteps:
        st = stats[fs.foot]
        entry = {"footstep": fs.index, "foot": fs.foot, "flat_frames": int(st["flat_count"][fs.index])}
        i = st["groups"].get(fs.index)
        if entry["flat_frames"] == 0:
            entry["vertical_max_m"] = entry["vertical_mean_m"] = None  # e.g. the last footprint: its heel strike
        else:
            entry["vertical_max_m"], entry["vertical_mean_m"] = float(st["v_max"][i]), float(st["v_mean"][i])
            entry["skate_m"] = float(st["skate"][i])
            entry["yaw_max_deg"] = float(st["yaw"][i])
        if i is not None:
            entry["horizontal_max_m"], entry["horizontal_mean_m"] = float(st["h_max"][i]), float(st["h_mean"][i])
        per_footstep.append(entry)
    return per_footstep, np.concatenate(all_h), np.concatenate(all_v)


def join_speeds(motion: Motion, joins: Sequence[int]) -> tuple[float, float]:
    """The fastest joint turn (degrees/s; the root's world rotation included) over the frame pairs around the
    steps' joins (the frames `joins` where steps start), and over all other pairs."""
    n = motion.frame_count
    speed = np.zeros(0)
    if n > 1:
        # angle_between per joint, maximised before the arccos (it decreases with |cos|): one arccos per frame
        q = motion.rotations
        norm = np.sqrt(np.einsum("fjk,fjk->fj", q, q))
        cos = np.abs(np.einsum("fjk,fjk->fj", q[1:], q[:-1])) / np.maximum(norm[1:] * norm[:-1], 1e-24)
        speed = np.degrees(2.0 * np.arccos(np.clip(np.min(cos, axis=1), 0.0, 1.0))) * motion.fps
    join_pairs = np.zeros(len(speed), bool)
    if len(joins) and len(speed):
        starts = np.asarray(joins)
        near = (starts[:, None] + np.arange(-2, 1)).ravel()  # the pairs b-2, b-1, b around each join b
        join_pairs[near[(near >= 0) & (near < len(speed))]] = True
    join_max = float(speed[join_pairs].max()) if join_pairs.any() else 0.0
    inside_max = float(speed[~join_pairs].max()) if (~join_pairs).any() else 0.0
    return join_max, inside_max


def unreachable_targets(owner: np.ndarray, missing: dict, weight: dict, phase: dict) -> list[dict]:
    """Where a locked ankle (weight over 0.5) missed its target by more than UNREACHABLE_M: per step, foot and
    phase, the frames and the largest miss. `owner` (F,): each frame's footstep; the others per foot (F,)."""
    unreachable = []
    for foot in FEET:
        bad = (missing[foot] > UNREACHABLE_M) & (weight[foot] > 0.5)
        for step_index, ph in sorted(set(zip(owner[bad].tolist(), phase[foot][bad].tolist()))):
            sel = bad & (owner == step_index) & (phase[foot] == ph)
            unreachable.append({"step": int(step_index), "foot": foot, "phase": PHASES[ph], "frames": int(sel.sum()),
                                "max_gap_m": float(missing[foot][sel].max())})
    return unreachable


def terrain_penetration(motion: Motion, legs: dict[str, Leg], feet: dict, phase: dict, terrain: Terrain) -> dict:
    """How deep the soles (heel to ball, and the toe tip) go into the terrain: in any frame, and in swing."""
    depth = {}
    for foot, leg in legs.items():
        ankle, foot_rot, _ = feet[foot]
        pts = ankle[:, None] + sole_points(leg, motion.skeleton, foot_rot, motion.rotations[:, leg.toe])
        depth[foot] = np.max(terrain.height_at(pts) - pts[..., 1], axis=1)
    everywhere = max(float(depth[f].max()) for f in FEET)
    swinging = np.concatenate([depth[f][phase[f] == PHASES.index("swing")] for f in FEET])
    return {"terrain_penetration_max_m": max(everywhere, 0.0),
            "swing_terrain_penetration_max_m": max(float(swinging.max()), 0.0) if swinging.size else 0.0}
