"""Import of raw walking capture (BVH clips) into a step library, with a summary of what was kept and why."""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from . import quat
from .bvh import BVHWarning, parse_bvh
from .capture import (SMOOTH_HZ, CaptureError, body_rooted, low_pass, partner_map, proportions_problem, recognise_rig, scaled_motion,
                      sides_problem, smooth_hz_problem, symmetric_motion, trim_glitches, unit_scale, up_problem,
                      with_toe_joints)
from .contacts import ContactSettings, detect_foot_contacts
from .gait import FEET, STEP_PARAMETERS, leg_tops, measure_step, rig_indices
from .library import Example, Library, ParameterSpec, mirror_example
from .motion import Motion
from .skeleton import in_subtrees
from .segment import (SteadySettings, ankle_height_from_contacts, find_steps, flat_poses, foot_points,
                      merge_near_duplicates, pin_stance_foot)
from .text import not_one_line, quoted

__all__ = ["CaptureError", "PreparedClips", "import_capture", "prepare_clips"]

UNITS = {"forward_m": "m", "lateral_m": "m", "rise_m": "m", "turn_deg": "deg"}
# A parameter varies in the library only when the examples spread at least this much along it; less is
# capture noise, and a domain that narrow would make walks refuse ordinary steps (stairs, curves).
MIN_SPREAD = {"forward_m": 0.02, "lateral_m": 0.05, "rise_m": 0.08, "turn_deg": 10.0}
DUPLICATE_TOLERANCE = np.array([0.03, 0.02, 0.02, 3.0])  # forward, lateral, rise m; turn deg
MIN_SECONDS = 0.5  # a clip shorter than this cannot hold a step
CAPTURE_FPS = (20.0, 1000.0)  # below, a foot's stance is a few frames (contacts hold at 30); capture runs at 24 to 480


def import_capture(
    clips: Sequence[tuple[str, str]],
    *,
    library_id: str,
    scale: float | None = None,
    mapping: Mapping[str, str] | None = None,
    cache_dir=None,
    title: str | None = None,
    contact_settings: ContactSettings | None = None,
    steady_settings: SteadySettings | None = None,
    smooth_hz: float | None = SMOOTH_HZ,
) -> tuple[Library, dict]:
    """Build a walking-step library from BVH clips given as (name, BVH text).

    Stable interface (the CLI `stopy import` and HTTP `POST /v1/libraries` call it):
    `scale` is metres per file unit (None: guessed from the leg length), `mapping` is role -> joint name
    (roles of engine.gait.ROLES; given entries override recognition), `smooth_hz` the cutoff of the low-pass
    the clips go through first (capture.low_pass; None or 0: kept as captured). Returns the library and a JSON-able
    summary: steps found/accepted/merged/rejected (with reasons), parameter ranges, interpolation errors
    before/after refinement. Raises CaptureError (a ValueError) with a message saying why on bad input.
    Nothing is written except the interpolator cache in `cache_dir`.
    """
    if not isinstance(library_id, str) or not library_id.strip():
        raise CaptureError("library id must be a non-empty string")
    prep = prepare_clips(clips, scale=scale, mapping=mapping, smooth_hz=smooth_hz)
    rig, partner, notes = prep.rig, prep.partner, prep.notes
    found = []
    clip_reports = []
    per_clip = []
    for name, m, offset in prep.clips:
        points = foot_points(m, rig)
        contacts = {f: detect_foot_contacts(*points[f], m.fps, f, contact_settings) for f in FEET}
        per_clip.append((name, m, offset, points, contacts))
    heights = [h for *_, pts, c in per_clip if (h := ankle_height_from_contacts(pts, c)) is not None]
    if not heights:
        raise CaptureError("no foot ever stands still on the ground in these clips: not walking capture")
    ankle_height = float(np.median(heights))
    for name, m, offset, points, contacts in per_clip:
        steps = find_steps(name, m, rig, contacts, ankle_height, steady_settings, offset)
        found += steps
        clip_reports.append({
            "name": name, "frames": m.frame_count + offset, "fps": round(m.fps, 4),
            "heel_strikes": {f: (contacts[f].strikes + offset).tolist() for f in FEET},
            "toe_offs": {f: (contacts[f].toe_offs + offset).tolist() for f in FEET},
            "steps_found": len(steps), "steps_accepted": sum(s.reason is None for s in steps),
        })
    accepted = [s for s in found if s.reason is None]
    rejected = [s for s in found if s.reason is not None]
    if not accepted:
        why = "; ".join(f"{s.name}: {s.reason}" for s in rejected[:8]) or "no heel strikes found (the feet never lift and land)"
        raise CaptureError(f"no steady walking steps in the clips ({len(found)} step(s) found): {why}")
    kept = merge_near_duplicates(found, DUPLICATE_TOLERANCE)
    flat = flat_poses(kept, rig, ankle_height, partner)
    if len(flat) < 2:
        raise CaptureError(f"steady steps were found for the {kept[0].swing_foot} foot only, and the skeleton's "
                           "left and right joints do not pair up by name to mirror them: pass clips with both")
    for s in kept:
        stance = "right" if s.swing_foot == "left" else "left"
        s.motion, s.skate = pin_stance_foot(s.motion, rig, stance, ankle_height, flat)
    examples = [Example(s.name, s.swing_foot, s.params.copy(), s.keytimes.copy(), s.motion) for s in kept]
    if partner is not None:
        examples = symmetric_posture(examples, rig, partner)
    mirrored = [] if partner is None else _mirrors(examples, rig, ankle_height, partner)
    if not {e.foot for e in examples + mirrored} >= set(FEET):
        raise CaptureError(f"steady steps were found for the {examples[0].foot} foot only, and the skeleton's "
                           "left and right joints do not pair up by name to mirror them: pass clips with both")
    examples += mirrored
    parameters = _parameter_specs(examples)
    names = [p.name for p in parameters]
    cols = [STEP_PARAMETERS.index(n) for n in names]
    lib_examples = [Example(e.name, e.foot, e.params[cols], e.keytimes, e.motion) for e in examples]
    library = Library.build(
        library_id, title or f"{library_id} (imported capture)", lib_examples[0].motion.skeleton, lib_examples,
        parameters, rig, ankle_height=ankle_height, mirror=False, cache_dir=cache_dir,
    )
    summary = {
        "library": library_id,
        "unit": prep.unit_message,
        "scale_to_m": prep.metres,
        "smooth_hz": prep.smooth_hz,
        "rig": rig,
        "ankle_height_m": round(ankle_height, 4),
        "notes": notes,
        "clips": clip_reports,
        "steps_found": len(found),
        "steps_accepted": len(accepted),
        "steps_merged": len(accepted) - len(kept),
        "steps_rejected": [s.describe() for s in rejected],
        "accepted": [s.describe() for s in accepted],
        "mirrored": [e.name for e in mirrored],
        "example_count": len(lib_examples),
        "parameters": [p.to_dict() for p in parameters],
        "held_at_typical": {n: round(float(np.median([e.params[STEP_PARAMETERS.index(n)] for e in examples])), 4)
                            for n in STEP_PARAMETERS if n not in names},
        "interpolation": library.interpolation,
    }
    return library, summary


@dataclass
class PreparedClips:
    """Clips in metres on one skeleton (toe joints added where missing, left/right averaged, glitches cut)."""

    clips: list[tuple[str, Motion, int]]  # (name, motion, frames dropped at the start)
    rig: dict[str, str]
    partner: np.ndarray | None  # left/right joint pairs, None when they do not pair up
    metres: float
    unit_message: str
    notes: list[str]
    smooth_hz: float | None = None  # the low-pass cutoff the clips went through (None: as captured)


def prepare_clips(clips: Sequence[tuple[str, str]], *, scale: float | None = None,
                  mapping: Mapping[str, str] | None = None, smooth_hz: float | None = SMOOTH_HZ) -> PreparedClips:
    """Parse, check and normalise (name, BVH text) clips for contact detection and segmentation."""
    if not clips:
        raise CaptureError("no clips given: pass one or more BVH files")
    if (problem := smooth_hz_problem(smooth_hz)) is not None:
        raise CaptureError(problem)
    smooth_hz = float(smooth_hz) if smooth_hz else None
    parsed = [_parse(name, text) for name, text in clips]
    rooted = []
    for name, m, _ in parsed:
        try:
            rooted.append((name, *body_rooted(m)))
        except CaptureError as e:
            raise CaptureError(f"{name}: {e}") from None
    motions = [(name, m) for name, m, _ in rooted]
    first_name, first = motions[0]
    for name, m in motions[1:]:
        _same_skeleton(first_name, first, name, m)
    for joint in first.skeleton.names:  # (they are printed: the library's detail, `stopy bvh info`)
        if (problem := not_one_line(joint)) is not None:
            raise CaptureError(f"{first_name}: joint {quoted(joint)} {problem}: a joint name is one line of printable text")
    rig = recognise_rig(first.skeleton, mapping)
    if (problem := proportions_problem(first.skeleton, rig)) is not None:
        raise CaptureError(f"{first_name}: {problem}")
    metres, unit_message = unit_scale(first.skeleton, scale)
    notes = [unit_message] + [note for _, _, read in parsed for note in read]
    notes += list(dict.fromkeys(note for _, _, folded in rooted for note in folded))  # (once, not once a clip)
    prepared = []
    partner = None
    toe_notes: list[str] = []
    for name, m in motions:
        if not CAPTURE_FPS[0] <= m.fps <= CAPTURE_FPS[1]:
            raise CaptureError(f"{name}: {m.fps:g} frames a second ({m.frame_count} frames, {m.duration:.3g} s): walking "
                               f"capture is read at {CAPTURE_FPS[0]:g} to {CAPTURE_FPS[1]:g} fps (its Frame Time from "
                               f"{1 / CAPTURE_FPS[1]:g} to {1 / CAPTURE_FPS[0]:g} s)")
        m, full_rig, toe_notes = with_toe_joints(scaled_motion(m, metres), rig)
        positions = m.global_positions()
        if (problem := up_problem(m.skeleton, positions, full_rig)) is not None:
            raise CaptureError(f"{name}: {problem}")
        if (problem := sides_problem(m.skeleton, positions, full_rig)) is not None:
            raise CaptureError(f"{name}: {problem}", field="mapping" if mapping else None)
        partner = partner_map(m.skeleton, full_rig)
        if partner is not None:
            m, change = symmetric_motion(m, partner)
            if change > 0.005:
                notes.append(f"{name}: left and right bones averaged (up to {100 * change:.1f} cm) so mirror images are exact")
        m, cut_start, cut_end = trim_glitches(m)
        if cut_start or cut_end:
            notes.append(f"{name}: dropped {cut_start} frame(s) at the start and {cut_end} at the end (pose jumps)")
        if smooth_hz:
            smoothed = low_pass(m, smooth_hz)
            if smoothed is not m:
                legs = list(rig_indices(m.skeleton, full_rig, [f"{f}_{r}" for f in FEET for r in ("hip", "knee", "ankle", "toe")]).values())
                notes.append(f"{name}: low-passed at {smooth_hz:g} Hz; the legs' fastest turn "
                             f"{m.turn_speeds()[:, legs].max():,.0f} -> {smoothed.turn_speeds()[:, legs].max():,.0f} deg/s")
            else:
                notes.append(f"{name}: kept as captured: {smooth_hz:g} Hz is not below 0.45 x its {m.fps:g} fps")
            m = smoothed
        if m.frame_count < MIN_SECONDS * m.fps:
            raise CaptureError(f"{name}: only {m.frame_count} usable frames ({m.duration:.2f} s); a step needs at least {MIN_SECONDS} s")
        prepared.append((name, m, cut_start))
    notes += toe_notes
    if partner is None:
        notes.append("left and right joints do not pair up by name: no mirroring")
    return PreparedClips(prepared, full_rig, partner, metres, unit_message, notes, smooth_hz)


def _parse(name: str, text: str) -> tuple[str, Motion, list[str]]:
    """The clip's motion, and what its reading noticed (BVHWarnings, "name:LINE: message") as notes."""
    if not isinstance(text, str) or not text.strip():
        raise CaptureError(f"{name}: empty file")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", BVHWarning)
            motion = parse_bvh(text)
    except ValueError as e:  # BVHError is a ValueError with "LINE: reason"
        raise CaptureError(f"{name}: not a readable BVH file: {e}") from None
    for w in caught:  # anything else it warned of goes on as a warning
        if not isinstance(w.message, BVHWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if motion.frame_count < 3:
        raise CaptureError(f"{name}: has {motion.frame_count} frame(s); walking capture needs at least {MIN_SECONDS} s")
    return name, motion, [f"{name}:{w.message}" for w in caught if isinstance(w.message, BVHWarning)]


def _same_skeleton(name_a: str, a: Motion, name_b: str, b: Motion) -> None:
    sa, sb = a.skeleton, b.skeleton
    if sa.names != sb.names or not np.array_equal(sa.parents, sb.parents):
        raise CaptureError(f"{name_b} has another skeleton than {name_a} (joints differ): import them as separate libraries")
    size = np.abs(sa.offsets).max()
    if np.abs(sa.offsets - sb.offsets).max() > 0.01 * size:
        raise CaptureError(f"{name_b} has other bone lengths than {name_a} (another performer?): import them separately")
    if abs(a.fps - b.fps) > 1e-3 * a.fps:
        raise CaptureError(f"{name_b} runs at {b.fps:g} fps and {name_a} at {a.fps:g}: give clips of one frame rate")


def symmetric_posture(examples: list[Example], rig: Mapping[str, str], partner: np.ndarray) -> list[Example]:
    """The examples with the body above the legs held as its own mirror image holds it, on average: each joint's
    mean rotation over every frame is turned halfway to its mirror image's. A performer whose head stays turned
    10 deg to one side gave the mirrored steps the other side, and a walk of captured and mirrored steps turned
    its head from one side to the other at every step (30 deg at 180 deg/s)."""
    skeleton = examples[0].motion.skeleton
    legs = in_subtrees(skeleton.parents, leg_tops(skeleton, rig))
    body = np.flatnonzero(~legs)[1:]  # neither the root (the steps' placing) nor a leg (its foot's contacts)
    rotations = np.concatenate([e.motion.rotations[:, body] for e in examples])
    mean = quat.normalize(np.sum(quat.align_hemisphere(rotations, rotations[:1]), axis=0))
    everything = quat.identity(skeleton.joint_count)
    everything[body] = mean
    image = everything[partner] * np.array([1.0, -1.0, -1.0, 1.0])  # (mirror_motion's reflection)
    halfway = quat.normalize(mean + quat.align_hemisphere(image[body], mean))
    correction = quat.mul(halfway, quat.inv(mean))
    out = []
    for e in examples:
        rot = e.motion.rotations.copy()
        rot[:, body] = quat.mul(correction, rot[:, body])
        motion = Motion(e.motion.skeleton, e.motion.fps, e.motion.root_positions, rot, e.motion.translations)
        out.append(Example(e.name, e.foot, e.params, e.keytimes, motion))
    return out


def _mirrors(examples: list[Example], rig: Mapping[str, str], ankle_height: float, partner: np.ndarray) -> list[Example]:
    """Mirror images (Library's mirroring) of every example for the other foot, re-measured on the real
    skeleton (capture is not exactly symmetric), minus those that nearly duplicate a step of that foot.

    Mirroring all of them, not only into a missing side, gives both feet the whole parameter domain:
    captured steps are few, and a foot blending two close examples would extrapolate over the rest.
    Stored as examples of their own (mirror_of cleared) so a saved library keeps them.
    """
    out: list[Example] = []
    for e in examples:
        m = mirror_example(e, partner)
        params = measure_step(m.motion, m.keytimes, rig, m.foot, ankle_height)
        same_foot = [x.params for x in examples + out if x.foot == m.foot]
        if any(np.all(np.abs(params - p) <= DUPLICATE_TOLERANCE) for p in same_foot):
            continue
        out.append(Example(m.name, m.foot, params, m.keytimes, m.motion))
    return out


def _parameter_specs(examples: list[Example]) -> list[ParameterSpec]:
    """Parameters the examples really vary (forward always), ranges from the examples."""
    p = np.stack([e.params for e in examples])
    specs = []
    per_foot = min(sum(e.foot == f for e in examples) for f in FEET)
    for k, name in enumerate(STEP_PARAMETERS):
        lo, hi = float(p[:, k].min()), float(p[:, k].max())
        # Each varied parameter needs about two examples per foot beyond the first.
        if name != "forward_m" and (hi - lo < MIN_SPREAD[name] or per_foot < 2 * (len(specs) + 1) + 1):
            continue
        if hi - lo < MIN_SPREAD[name]:
            mid = 0.5 * (lo + hi)
            lo, hi = mid - MIN_SPREAD[name] / 2, mid + MIN_SPREAD[name] / 2
        specs.append(ParameterSpec(name, UNITS[name], lo, hi, float(np.clip(np.median(p[:, k]), lo, hi))))
    return specs
