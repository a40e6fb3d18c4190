"""One step realised by the walk synthesiser (SEED §5's run-time correction): the blended step planted on its
footprints by foot locking, in the stance frame, so a single step obeys the same contacts as a walk."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from . import quat
from .footlock import foot_points
from .gait import STEP_PARAMETERS, measure_step, other_foot, step_footprints
from .motion import Motion
from .terrain import Terrain
from .text import against
from .feet import library_legs, sole_points
from .footsteps import LIMIT_SLACK, WalkError, beyond_reach, hard_limits, validate_walk
from .walk import LOCK_FADE_S, WalkSynthesizer
from .walklock import SWING_CLEARANCE_M

TERRAIN_CELL_M = 0.02  # heightfield spacing: fine enough that the edges between footprint levels are sharp
TERRAIN_MARGIN_M = 0.5  # the heightfield reaches this far beyond the footprints (outside it, edge values)
STEP_CLEARANCE_M = 0.03  # at its highest, the swing foot's lowest point is this far above the higher ground ...
CLEARANCE_MARGIN_M = 0.006  # ... plus this (the walk keeps feet SWING_CLEARANCE_M above its terrain)
RIDGE_PASSES = 2  # at most this many walks over a ridge (the second with the ridge raised by the shortfall)
RIDGE_RADIUS_M = 0.04  # the virtual ridge that enforces it: a disc around the blend's highest swing point


def footprint_terrain(prints, ridge=None, foot_centre_m: float = 0.0, cell_m: float = TERRAIN_CELL_M,
                      margin_m: float = TERRAIN_MARGIN_M) -> Terrain:
    """A heightfield of flat levels: every cell takes the height of the nearest foot (its centre lies
    `foot_centre_m` ahead of the footprint), like treads of a stair, so swing feet clear the edge between two
    levels. `ridge` ((x, z), height) raises a disc of RIDGE_RADIUS_M to at least that height: the walk lifts
    the swing foot over it."""
    xz = np.array([[p[0] + foot_centre_m * np.sin(yaw), p[2] + foot_centre_m * np.cos(yaw)] for p, yaw in prints])
    heights = np.array([p[1] for p, _ in prints])
    # Cells at x = k·cell_m, symmetric about x = 0: a right step's terrain is the left step's mirror image.
    half = np.ceil((np.abs(xz[:, 0]).max() + margin_m) / cell_m)
    x = cell_m * np.arange(-half, half + 1)
    z = xz[:, 1].min() - margin_m + cell_m * np.arange(np.ceil((np.ptp(xz[:, 1]) + 2 * margin_m) / cell_m) + 1)
    lo = np.array([x[0], z[0]])
    cells = np.stack(np.meshgrid(x, z, indexing="xy"), axis=-1)  # (rows = z, cols = x, 2)
    grid = heights[np.argmin(np.sum(np.square(cells[:, :, None, :] - xz), axis=-1), axis=-1)]
    if ridge is not None:
        centre, height = ridge
        inside = np.sum(np.square(cells - np.asarray(centre, dtype=float)), axis=-1) <= RIDGE_RADIUS_M**2
        grid = np.where(inside, np.maximum(grid, height), grid)
    return Terrain(lo, cell_m, grid)


def foot_centre(library, foot: str) -> float:
    """How far ahead of the ankle (m, along the foot) the middle of the flat foot's sole lies: heel to toe tip."""
    leg = library_legs(library)[foot]
    sole = sole_points(leg, library.skeleton, leg.flat_rotation, np.array([0.0, 0.0, 0.0, 1.0]))
    heading = quat.mul_vec(leg.flat_rotation, library.skeleton.offsets[leg.toe])
    forward = np.array([heading[0], 0.0, heading[2]]) / np.hypot(heading[0], heading[2])
    along = sole @ forward
    return float(0.5 * (along.min() + along.max()))


def swing_peak(library, motion: Motion, keytimes: np.ndarray, foot: str, terrain: Terrain | None = None,
               level: float | None = None) -> tuple[np.ndarray, float]:
    """The swing foot's highest lowest sole point (heel, ball, toe tip) in flight, from toe-off (K1) until the
    landing fades in: its (x, z) and height. With a terrain and a level, only where that point is above
    ground of that level (e.g. the tread a step down leaves), when there is such a frame."""
    leg = library_legs(library)[foot]
    ankle, rotation, _ = foot_points(library.skeleton, leg, motion.root_positions, motion.rotations)
    points = ankle[:, None] + sole_points(leg, library.skeleton, rotation, motion.rotations[:, leg.toe])
    # Before the landing fades in: there the walk lifts the foot fully (see engine.walk LOCK_FADE_S).
    landing = min(LOCK_FADE_S, 0.3 * (keytimes[-1] - keytimes[1]))
    flight = np.flatnonzero((motion.times > keytimes[1]) & (motion.times < keytimes[-1] - landing))
    if not len(flight):
        flight = np.arange(motion.frame_count)
    lowest = points[flight, np.argmin(points[flight, :, 1], axis=-1)]
    if terrain is not None and level is not None:
        over = terrain.height_at(lowest) >= level - 1e-6
        if over.any():
            lowest = lowest[over]
    top = lowest[np.argmax(lowest[:, 1])]
    return top[[0, 2]], float(top[1])


def requested_params(library, params: Mapping[str, float]) -> tuple[dict[str, float], dict[str, float]]:
    """The library's parameters as asked for (their typical value where not given), and the step parameters it
    does not vary, as given; a step nobody can take is a WalkError naming it, as a walk refuses it."""
    known = [spec.name for spec in library.parameters]
    requested = {spec.name: float(params.get(spec.name, spec.typical)) for spec in library.parameters}
    # (with foot locking the footprints are put where the parameters the library does not vary say)
    given = {n: float(params[n]) for n in params if n not in known and n in STEP_PARAMETERS}
    errors = impossible_params(hard_limits(library), {**requested, **given})
    if errors:
        raise WalkError(errors)
    return requested, given


def planted_step(library, params: Mapping[str, float], foot: str, fps: float = 60.0, *,
                 foot_locking: bool = True) -> tuple[Motion, np.ndarray, dict]:
    """One step of `library` landing the swing `foot` on the footprint given by `params`, realised by the walk
    synthesiser (engine.walk: offset smoothing, foot locking by leg IK, swing feet lifted over terrain) on
    the steady-state footprints i-2, i-1, i over a terrain of their levels, and cut out of that walk.
    Where the swing foot would pass less than STEP_CLEARANCE_M above the higher ground, the walk is run
    again over a small ridge at its highest point, so the lift of the walk raises it there.

    Returns (motion in the stance frame, frames at K0 + k/fps with the last on the heel strike (held: less
    than a frame after the one before, as in a walk), keytimes K0..K_last in seconds from the first frame,
    info). Parameters the library does not vary take the value the blended step realises. `info` holds the
    clamped `params`, `clamped`, `duration_s`, `footprints` ([{foot, position, yaw_deg}] of i-2, i-1, i),
    `ridge` (None or {x, z, height_m}) and the walk's `metrics`. With `foot_locking=False`: the raw blend
    (`Library.blend(...).to_motion(fps)`).
    """
    requested, given = requested_params(library, params)
    clamped_params, clamped = library.clamp(requested)
    blend = library.blend(clamped_params, foot)
    keytimes = blend.keytimes - blend.keytimes[0]
    info = {"params": dict(clamped_params), "clamped": bool(clamped), "requested": {**requested, **given},
            "duration_s": float(blend.duration)}
    if not foot_locking:
        return blend.to_motion(fps), keytimes, {**info, "footprints": None, "metrics": None}

    library_legs(library)  # a library that cannot walk (no legs, no ankle height) says so as a walk does
    realised = dict(clamped_params)
    missing = [name for name in STEP_PARAMETERS if name not in realised]
    if missing:
        measured = measure_step(blend.to_motion(library.fps), keytimes, library.rig, foot, library.ankle_height,
                                getattr(library, "flat_foot", None))
        realised.update({n: given.get(n, measured[STEP_PARAMETERS.index(n)]) for n in missing})
    prints = step_footprints(realised, foot)
    feet = [foot, other_foot(foot), foot]
    footsteps = [{"foot": f, "position": [float(v) for v in pos], "yaw_deg": float(np.degrees(yaw))}
                 for f, (pos, yaw) in zip(feet, prints)]
    # Swing feet clear the footprints' levels; where the blend's swing foot stays lower than
    # STEP_CLEARANCE_M above the higher ground at its highest over that ground, a second pass lifts it over
    # a ridge there (over the higher tread: a ridge above the lower one would hold the foot up and drop it).
    higher = max(float(prints[0][0][1]), float(prints[2][0][1]))
    centre_m = foot_centre(library, foot)
    levels = footprint_terrain(prints, foot_centre_m=centre_m)
    motion, walk, start = _walk_step(library, footsteps, levels, fps)
    info["ridge"] = None
    centre, peak = swing_peak(library, motion, keytimes - start, foot, levels, higher)
    wanted = higher + STEP_CLEARANCE_M + CLEARANCE_MARGIN_M
    ridge_height = wanted - SWING_CLEARANCE_M
    for _ in range(RIDGE_PASSES):
        if peak >= wanted:
            break
        if info["ridge"] is not None:
            ridge_height += wanted - peak  # the lift fell short (e.g. the landing fading in): raise the ridge
        motion, walk, start = _walk_step(library, footsteps, footprint_terrain(prints, (centre, ridge_height), centre_m), fps)
        info["ridge"] = {"x": float(centre[0]), "z": float(centre[1]), "height_m": float(ridge_height)}
        peak = swing_peak(library, motion, keytimes - start, foot, levels, higher)[1]
    info.update(footprints=footsteps, metrics=walk.metrics, start_offset_s=float(start))
    return motion, keytimes - start, info


def impossible_params(limits: Mapping[str, tuple[float, float]], values: Mapping[str, float]) -> list[dict]:
    """Errors naming the step parameters in `values` no step can take (beyond their hard `limits`, as
    engine.footsteps.hard_limits gives them), or, all in reach, footprints farther apart than a step spans."""
    errors = [{"footstep": None, "field": f"params.{name}",
               "message": f"{name} = {against(v, lo, hi)} is no step anyone can take (from {lo:.3g} to {hi:.3g})"}
              for name, v, lo, hi in beyond_reach(limits, values)]
    span, most = float(np.hypot(values.get("forward_m", 0.0), values.get("lateral_m", 0.0))), limits["span_m"][1]
    if not errors and span > most + LIMIT_SLACK:
        errors.append({"footstep": None, "field": "params", "message": f"forward_m and lateral_m put the footprints "
                       f"{against(span, most)} m apart: no step anyone can take (a step spans at most {most:.3g} m)"})
    return errors


def _walk_step(library, footsteps, terrain, fps: float):
    """The walk over footsteps i-2, i-1, i and the frames of its last step: (motion, walk, time of its first
    frame after the step's K0)."""
    parsed, plans, terrain = validate_walk(library, footsteps, fps=fps, terrain=terrain)
    synth = WalkSynthesizer(library, fps=fps, foot_locking=True, terrain=terrain)
    # The clock starts the first (mirrored) step a fraction of a frame late, so that the frames of this
    # step fall on its K0 + k/fps as in Library.blend(...).to_motion(fps).
    first_duration = library.blend(plans[0].params, plans[0].foot).duration
    synth.clock = -(first_duration - np.floor(first_duration * fps + 1e-6) / fps)
    clock0 = synth.clock
    synth.add_planned(parsed, plans, last=True)
    walk = synth.walk()
    step = walk.steps[-1]
    motion = walk.motion[step["start_frame"]:step["end_frame"] + 1]
    return motion, walk, step["start_frame"] / fps - (clock0 + walk.steps[0]["duration_s"])
