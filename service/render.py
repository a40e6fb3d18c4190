"""Contact sheets of a motion: stick figures at regular times from the side and from above, with footprints."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from engine import quat
from engine.motion import Motion
from engine.skeleton import Skeleton
from engine.terrain import MAX_ABS_M

FOOT_BACK, FOOT_FRONT, FOOT_HALF_WIDTH = 0.06, 0.20, 0.045  # footprint outline around the ankle's ground point
SET_OFF_M = 0.25  # the way a walk sets off: where its root first gets this far from where it started
MAX_RENDER_M = 2.0 * MAX_ABS_M  # roots and footprints drawn: a walk on footprints at the edge of their range renders
MAX_OFFSET_M = 1e3  # a joint's offset from its parent (a skeleton in centimetres is still far within it)


class RenderError(ValueError):
    """An input that cannot be drawn (unreadable file, no frames, unknown format)."""


@dataclass
class Footprint:
    foot: str  # 'left' | 'right'
    position: np.ndarray  # (3,) ground point below the ankle
    yaw: float  # radians, heading heel -> toe


def motion_from_json(doc: dict) -> Motion:
    """A Motion from Stopy's motion JSON (a walk or step answer: skeleton, fps, root_positions, rotations)."""
    try:
        joints = doc["skeleton"]["joints"]
        names, parents, offsets = ([j[key] for j in joints] for key in ("name", "parent", "offset"))
    except KeyError as e:
        raise RenderError(f"motion JSON lacks the field {e}") from None
    except TypeError as e:
        raise RenderError(f"motion JSON is malformed: {e}") from None
    bad = next((k for k, name in enumerate(names) if not (isinstance(name, str) and name)), None)
    if bad is not None:
        raise RenderError(f"motion JSON: skeleton.joints[{bad}].name must be a non-empty string, got {names[bad]!r}")
    offsets = [_point(o, f"motion JSON: skeleton.joints[{k}].offset", MAX_OFFSET_M) for k, o in enumerate(offsets)]
    try:
        skeleton = Skeleton(names, parents, offsets)
        fps, root = float(doc["fps"]), np.asarray(doc["root_positions"], dtype=float)
        rotations = np.asarray(doc["rotations"], dtype=float)
    except KeyError as e:
        raise RenderError(f"motion JSON lacks the field {e}") from None
    except (TypeError, ValueError) as e:
        raise RenderError(f"motion JSON is malformed: {e}") from None
    # named in the answer's words (matplotlib's and numpy's were about figure sizes and gradients)
    if not (np.isfinite(fps) and fps > 0):
        raise RenderError(f"motion JSON: fps must be a positive number, got {doc['fps']!r}")
    if root.ndim != 2 or root.shape[1:] != (3,) or len(root) < 2:
        raise RenderError(f"motion JSON: root_positions must hold 2 or more [x, y, z] frames, got shape {root.shape}")
    if rotations.shape != (len(root), skeleton.joint_count, 4):
        raise RenderError(f"motion JSON: rotations must be {len(root)} frames of {skeleton.joint_count} [x, y, z, w] "
                          f"quaternions (one a joint), got shape {rotations.shape}")
    if not (np.all(np.isfinite(root)) and np.all(np.isfinite(rotations))):
        raise RenderError("motion JSON: root_positions and rotations must be finite numbers (null is none)")
    if np.abs(root).max() > MAX_RENDER_M:
        raise RenderError(f"motion JSON: root_positions must lie within ±{MAX_RENDER_M:g} m")
    size = np.abs(rotations).max(axis=-1)  # (their length, computed without overflow)
    length = size * np.linalg.norm(rotations / np.maximum(size, 1e-300)[..., None], axis=-1)
    if not np.all((length > 1e-6) & (length < 1e6)):
        raise RenderError("motion JSON: rotations must be quaternions of length near 1 (between 1e-6 and 1e6)")
    return Motion(skeleton, fps, root, rotations / length[..., None])


def _point(value, what: str, limit: float) -> np.ndarray:
    """[x, y, z] as 3 finite numbers within ±limit metres, or a RenderError naming `what`."""
    try:
        point = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        point = None
    if point is None or point.shape != (3,) or not np.all(np.isfinite(point)):
        raise RenderError(f"{what} must be [x, y, z], three finite numbers, got {value!r}")
    if np.abs(point).max() > limit:
        raise RenderError(f"{what} must lie within ±{limit:g} m, got {value!r}")
    return point


def footprints_from_json(doc: dict) -> list[Footprint]:
    """Footprints of a course or request (`footsteps: [{foot, position, yaw_deg}]`), if it has any."""
    out = []
    for k, f in enumerate(doc.get("footsteps") or []):
        try:
            foot, position, yaw = str(f["foot"]), f["position"], float(f.get("yaw_deg", 0.0))
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise RenderError(f"footstep {k} is malformed: {e}") from None
        if not np.isfinite(yaw):
            raise RenderError(f"footstep {k}: yaw_deg must be a finite number, got {f.get('yaw_deg')!r}")
        out.append(Footprint(foot, _point(position, f"footstep {k}: position", MAX_RENDER_M), np.radians(yaw)))
    return out


def load_motion(path: str | Path) -> tuple[Motion, list[Footprint]]:
    """A BVH file (any unit; metres assumed unless it looks like centimetres) or a motion JSON file."""
    path = Path(path)
    if path.suffix.lower() == ".bvh":
        from engine.bvh import BVHError, read_bvh
        from engine.units import guess_unit

        try:
            motion = read_bvh(path)
            scale = guess_unit(motion.skeleton).scale_to_m
            if scale != 1.0:
                motion = read_bvh(path, scale=scale)
        except BVHError as e:  # ("198: not a finite number" named no file)
            raise RenderError(f"{path}:{e.line}: {e.reason}" if e.line is not None else f"{path}: {e.reason}") from None
        if motion.frame_count < 2:  # (numpy's "too small to calculate a numerical gradient")
            raise RenderError(f"{path}: has {motion.frame_count} frame; a contact sheet draws motions of 2 frames or more")
        return motion, []
    if path.suffix.lower() == ".json":
        doc = read_json(path, "not valid JSON")
        if not isinstance(doc, dict) or "root_positions" not in doc:
            raise RenderError(f"{path}: no frames (root_positions); render a walk answer, e.g. from `stopy walk`")
        return motion_from_json(doc), footprints_from_json(doc)
    raise RenderError(f"{path}: expected a .bvh or .json file")


def read_json(path: str | Path, what: str):
    """The JSON document in `path`; unreadable, a RenderError `path: what (why)`."""
    from service.commands.inputs import read_input
    from service.errors import unreadable_json

    try:
        return json.loads(read_input(path).decode("utf-8-sig"))
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        raise RenderError(f"{path}: {what} ({unreadable_json(e)})") from None


def _foot_joints(skeleton: Skeleton) -> dict[str, tuple[int, int | None]]:
    """(ankle, toe) joint indices per foot, found by name."""
    out = {}
    for side in ("left", "right"):
        names = [(i, n.lower()) for i, n in enumerate(skeleton.names)]
        mine = [(i, n) for i, n in names if side in n or n.startswith(side[0]) and n[1:2].isupper()]
        ankle = next((i for i, n in mine if "foot" in n or "ankle" in n), None)
        toe = next((i for i, n in mine if "toe" in n), None)
        if ankle is not None:
            out[side] = (ankle, toe)
    return out


def detect_footprints(motion: Motion, speed_limit: float = 0.15, min_duration: float = 0.1) -> list[Footprint]:
    """Footprints where an ankle stays still: mean ankle ground point at the height of the foot's lowest
    point (ankle, toe joint, their end sites)."""
    grot, gpos = motion.global_transforms()
    out = []
    for foot, (ankle, toe) in _foot_joints(motion.skeleton).items():
        a = gpos[:, ankle]
        points = [a] if toe is None else [a, gpos[:, toe]]
        for j in (ankle, toe):
            if j is not None and j in motion.skeleton.end_sites:
                points.append(gpos[:, j] + quat.mul_vec(grot[:, j], motion.skeleton.end_sites[j]))
        lowest = np.min(np.stack([p[:, 1] for p in points]), axis=0)
        speed = np.linalg.norm(np.gradient(a[:, [0, 2]], axis=0), axis=-1) * motion.fps
        still = speed < speed_limit
        edges = np.flatnonzero(np.diff(np.concatenate([[0], still.astype(int), [0]])))
        for start, stop in zip(edges[::2], edges[1::2]):
            if (stop - start) / motion.fps < min_duration:
                continue
            run = slice(start, stop)
            position = np.array([a[run, 0].mean(), lowest[run].min(), a[run, 2].mean()])
            yaw = 0.0
            if toe is not None:
                d = (gpos[run, toe] - a[run]).mean(axis=0)
                yaw = float(np.arctan2(d[0], d[2]))
            out.append(Footprint(foot, position, yaw))
    out.sort(key=lambda f: f.position[2])
    return out


def _plane_frame(motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """Origin and unit 'along' direction (x, z) of the walk's horizontal travel: the way its root spreads most,
    pointing the way it sets off (a walk that turns back ends near its start, so start to end says little)."""
    root = motion.root_positions[:, [0, 2]]
    centred = root - root.mean(axis=0)
    spread, ways = np.linalg.eigh(centred.T @ centred)
    if spread[-1] <= 1e-12 * max(len(root), 1):  # stepping in place: the default heading, +Z
        return root[0], np.array([0.0, 1.0])
    along = ways[:, -1]
    gone = root - root[0]
    away = np.flatnonzero(np.linalg.norm(gone, axis=-1) > SET_OFF_M)
    lead = gone[away[0]] if len(away) else gone[-1]
    return root[0], along if lead @ along >= 0.0 else -along


def render_contact_sheet(
    motion: Motion,
    out_path: str | Path,
    *,
    footprints: Sequence[Footprint] | None = None,
    figures: int | None = None,
    title: str | None = None,
    dpi: int = 110,
    terrain=None,
) -> Path:
    """Write a PNG: side view (distance along the walk vs height) over a top view, figures at regular times; with
    a `terrain` (engine.terrain.Terrain), the side view shows the ground under the walker's path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import cm
    from matplotlib.collections import LineCollection

    if motion.frame_count == 0:
        raise RenderError("the motion has no frames")
    grot, gpos = motion.global_transforms()
    skel = motion.skeleton
    if footprints is None or len(footprints) == 0:
        footprints = detect_footprints(motion)
    origin, along = _plane_frame(motion)
    across = np.array([along[1], -along[0]])  # left of the travel direction (yaw 0: +Z along, +X left)

    def project(p):  # (..., 3) -> along, across, height
        h = p[..., [0, 2]] - origin
        return h @ along, h @ across, p[..., 1]

    count = figures or int(np.clip(round(motion.duration / 0.18), 6, 40))
    frames = np.unique(np.linspace(0, motion.frame_count - 1, count).round().astype(int))
    bones = [(int(p), j) for j, p in enumerate(skel.parents) if p >= 0]
    ends = [(j, gpos[:, j] + quat.mul_vec(grot[:, j], off)) for j, off in skel.end_sites.items()]
    left = {j for j, n in enumerate(skel.names) if "left" in n.lower()}

    every = np.concatenate([gpos.reshape(-1, 3)] + [site for _, site in ends])
    a_all, c_all, y_all = project(every)
    fp_points = np.array([fp.position for fp in footprints]).reshape(-1, 3)
    fa, fc, fy = project(fp_points)
    margin = 0.25
    a_lim = (min(a_all.min(), fa.min(initial=np.inf)) - margin, max(a_all.max(), fa.max(initial=-np.inf)) + margin)
    y_lim = (min(y_all.min(), fy.min(initial=np.inf)) - 0.1, y_all.max() + 0.1)
    if terrain is not None:  # the highest ground under the root's path and the footprints, per centimetre along the walk
        path = np.concatenate([motion.root_positions, fp_points])
        ga, _, _ = project(path)
        bins = np.floor((ga - ga.min()) / 0.01).astype(int)
        ground = np.full(bins.max() + 1, -np.inf)
        np.maximum.at(ground, bins, terrain.height(path[:, 0], path[:, 2]))
        seen = np.isfinite(ground)
        ground_a, ground_y = ga.min() + 0.01 * (np.flatnonzero(seen) + 0.5), ground[seen]
        y_lim = (min(y_lim[0], ground_y.min() - 0.1), y_lim[1])
    c_half = max(np.abs(c_all).max(), np.abs(fc).max(initial=0.0)) + margin
    width = a_lim[1] - a_lim[0]
    scale = float(np.clip(16.0 / width, 0.6, 3.0))  # inches per metre
    heights = [(y_lim[1] - y_lim[0]) * scale, 2 * c_half * scale]
    fig, (side, top) = plt.subplots(
        2, 1, figsize=(width * scale + 1.8, sum(heights) + 1.6), gridspec_kw={"height_ratios": heights}
    )
    colours = cm.viridis(frames / max(motion.frame_count - 1, 1))
    if terrain is not None:
        side.fill_between(ground_a, y_lim[0], ground_y, color="0.9", linewidth=0, zorder=0)
        side.plot(ground_a, ground_y, color="0.6", linewidth=0.8, zorder=0)

    for fp in footprints:
        heel_to_toe = np.array([np.sin(fp.yaw), 0.0, np.cos(fp.yaw)])
        sideways = np.array([np.cos(fp.yaw), 0.0, -np.sin(fp.yaw)])
        corners = np.array([fp.position + heel_to_toe * f + sideways * w
                            for f, w in ((-FOOT_BACK, -FOOT_HALF_WIDTH), (FOOT_FRONT, -FOOT_HALF_WIDTH * 0.8),
                                         (FOOT_FRONT, FOOT_HALF_WIDTH * 0.8), (-FOOT_BACK, FOOT_HALF_WIDTH))])
        a, c, y = project(corners)
        colour = "tab:blue" if fp.foot == "left" else "tab:red"
        top.fill(a, c, facecolor=colour, alpha=0.25, edgecolor=colour, linewidth=1.0)
        side.plot([a.min(), a.max()], [fp.position[1]] * 2, color=colour, linewidth=3, alpha=0.6, solid_capstyle="butt")

    # every figure's bones (parent -> joint) and end sites (joint -> site) as one collection a view: a rig of
    # thousands of joints draws in seconds (one artist a bone took minutes)
    starts = np.array([p for p, _ in bones] + [j for j, _ in ends], dtype=int)
    tips = np.concatenate([gpos[frames][:, [j for _, j in bones]]] + [site[frames][:, None] for _, site in ends], axis=1)
    a0, c0, y0 = project(gpos[frames][:, starts])  # (figures, segments)
    a1, c1, y1 = project(tips)
    widths = np.tile([1.8 if j in left else 1.2 for _, j in bones] + [1.2] * len(ends), len(frames))
    segment_colours = np.repeat(colours, len(starts), axis=0)
    for ax, (u0, u1) in ((side, (y0, y1)), (top, (c0, c1))):
        segments = np.stack([np.stack([a0, u0], -1), np.stack([a1, u1], -1)], axis=2).reshape(-1, 2, 2)
        ax.add_collection(LineCollection(segments, colors=segment_colours, linewidths=widths, alpha=0.9))

    side.set_xlim(*a_lim)
    top.set_xlim(*a_lim)
    side.set_ylim(*y_lim)
    top.set_ylim(-c_half, c_half)
    side.set_aspect("equal", adjustable="box")
    top.set_aspect("equal", adjustable="box")
    side.set_ylabel("height (m)")
    top.set_ylabel("left of travel (m)")
    top.set_xlabel("distance along the walk (m)")
    side.set_xlabel("distance along the walk (m)")
    side.set_title("side view", fontsize=9, loc="left")
    top.set_title("top view (footprints: blue left, red right)", fontsize=9, loc="left")
    for ax in (side, top):
        ax.grid(True, linewidth=0.3, alpha=0.5)
    sm = cm.ScalarMappable(cmap=cm.viridis, norm=matplotlib.colors.Normalize(0.0, max(motion.duration, 1e-6)))
    fig.colorbar(sm, ax=[side, top], fraction=0.02, pad=0.01, label="time (s)")
    # a title is drawn as written ($ would start matplotlib's math text)
    fig.suptitle(title.replace("$", r"\$") if title else f"{motion.frame_count} frames at {motion.fps:g} fps, "
                 f"{motion.duration:.2f} s", fontsize=11)
    out_path = Path(out_path)
    fig.savefig(out_path, dpi=dpi)
    plt.close(fig)
    return out_path
