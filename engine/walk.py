"""Walk synthesis (SEED §6): footprints in, one continuous walk out — steps blended from a library,
placed at their stance footprints, joined by offset smoothing on one clock, then feet locked by leg IK."""

# How the walk is built (conventions of this module):
# - Steps: footstep 0 is planted (heel strike) at frame 0; step i (i = 1 .. n-1) lands footstep i with the
#   other foot on footstep i-1, parameters measured by engine.gait.step_parameters. Step 1's swing foot
#   starts where the blended step puts it (the library's steady-state mirror behind footstep 0; a step up
#   carries over from its level twin, so that foot starts on footstep 0's level), so the walk begins in
#   stride and every listed footprint is stood on flat; the last frame is the heel strike on footstep n-1
#   (held for less than a frame when it falls between frames).
# - Time: step i owns the frames k with k/fps in [T_i, T_i+1) (T = sum of blended step durations), sampled
#   at K0 + k/fps - T_i on the blend's clock: no dropped or doubled time. `end_frame` is inclusive.
# - Carry-over: where a step's parameters differ from the step before's, its poses start as the blend at the
#   previous parameters (same generic time) and turn into its own by CARRY_OVER_SWING of its swing
#   (carry_over_strength): its foot takes off from the footprint really left, not the steady-state one.
# - Offset smoothing: D = previous step's last pose - this step's first pose, faded by 1 - smoothstep over
#   BLEND_WINDOW_S (capped to the step); root translation adds f·D, every joint rotation is pre-multiplied
#   by exp(f·log D) (= slerp(1, D, f)). With foot locking the root also adds g·E, E = previous step's last
#   velocity - this one's first, g = velocity_ease over the step: its speed carries across the join too.
# - Foot locking: engine.walklock.

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from . import quat
from .easing import smoothstep
from .feet import library_legs, pitch_deg, plane_tilt, slope_tilt, sole_heel, standing_ankle
from .footlock import legs_transforms
from .footsteps import (Footstep, StepPlan, WalkError, check_sequence, clamp_error, hard_limits, input_error, parse_footstep,
                        obstacle_errors, plan_step, validate_walk, walk_settings)
from .gait import FEET, leg_tops
from .kinematics import rotate_fixed
from .limits import MAX_FOOTSTEPS, MIN_FOOTSTEPS
from .motion import Motion
from .skeleton import in_subtrees
from .terrain import Terrain
from .walklock import FootLocking
from .walkmetrics import walk_metrics

BATCH_STEPS = 64  # steps of a known footstep list synthesised together (vectorised); live input goes one by one
CARRY_OVER_SWING = 0.45  # a step turns from the previous step's parameters into its own by this share of its swing ...
ROOT_CARRY_KNOTS = 7  # the root's carry-over follows the two blends' difference sampled this often a step ...
ROOT_RATE_S = 1e-3  # ... and its rate at the start over this long
CARRY_OVER_M = (0.01, 0.02)  # ... wholly where they differ by the second of these (gait_change), not at all below the first
BLEND_WINDOW_S = 0.25  # offset smoothing: the join offset fades out over this long (capped to the step) ...
# ... and the root's across the ground, with foot locking, over as much longer (up to the step) as keeps what its
# fading adds to the body's speed within this: a step that comes to a halt turning in (clamped to the library's
# shortest) starts with its pelvis 0.3 m ahead of where the walk's is, and faded over 0.25 s the body surged from
# 1.23 to 2.32 m/s. (Up and down it fades as the joints do: a library of level steps climbing stairs is raised a
# riser at every join, and faded slower its knees turned at up to 765 deg/s on 0.32 m treads at 120 fps, 433
# before.)
MAX_JOIN_SPEED_MS = 0.5
CARRIED_RISE_MS = (1.0, 1.5)  # a carried-over root's height follows the pose's share where that moves it up or down
# slower than the first of these, its own way (as across the ground) from the second: onto a 0.25 m box, 0.85 m on,
# then a 0.3 m step on it, the pose's share raised the pelvis 0.35 m in 0.2 s, at up to 2.4 m/s (now 1.2)
PARABOLA_FPS = 40.0  # up to this frame rate a step's first and last velocities come from a parabola, above from a chord
LOCK_RELEASE_S = 0.3  # after toe-off the foot-lock weight fades out over this long (capped to the swing) ...
LOCK_FADE_S = 0.12  # ... and before heel strike it fades in over this long, or as long as the landing's correction
LANDING_CORRECTION_M_S = 0.35  # takes at this mean speed (up to 0.4 of the swing, so it never overlaps the release) ...
# ... and is done as the blended heel comes down (within this of its height at heel strike, slower than this across):
# a captured step runs on to the foot standing flat, its heel down 0.1 s before K3, and a landing moved onto footprints
# wider apart than the capture's went on with the heel on the floor (it slid 27-64 mm) ...
TOUCHDOWN_M, TOUCHDOWN_M_S = 0.01, 0.65
LANDING_FASTEST_M_S = 1.0  # ... if the release leaves room for it at this mean speed at most; else it is done later
FLAT_TOLERANCE_M = 0.002  # a standing foot is flat while its ankle is this close to its lowest ...
FLAT_PITCH_DEG = 1.0  # ... and the heel-to-toe line this close to its flat-standing slope
# A swing foot's roll-off (K0..K1) counts as lasting at least this long (BatchRows.rolled_off): the other foot's
# roll-down and the rolling-off leg's softening reach (roll_in) and, over a terrain, its lift growing in, its toes
# drawing back out of a riser and the depth it stood in let go (its toe-off lift: engine.walklock.TOE_OFF_IN_S).
# An imported step starts as its stance foot settles, often as the other foot's toes leave (35_01's examples: K1
# 8-58 ms after K0, its blends 1-59 ms); these came in a frame, and on stairs the trailing foot rose 15 cm in one
# and its knee snapped at 1,380-4,206 deg/s at every join. GAIT.md's double support (~20 % of a step) is about
# 0.1 s; the default library's K0..K1 is 0.103 s at the least.
ROLL_OFF_MIN_S = 0.1
PLANTED_YAW_SWING = 0.5  # a standing foot keeps its footprint's yaw until this share of the swing (K1..K3), its own by K3


def gait_change(params: Mapping[str, float], previous: Mapping[str, float]) -> float:
    """How far apart two steps' parameters are, in metres (a degree of turn counts as a centimetre): about how
    far a step's take-off is from where its own steady state would have it after a step with `previous`."""
    return max((abs(v - previous.get(k, v)) * (0.01 if k == "turn_deg" else 1.0) for k, v in params.items()), default=0.0)


def carry_over_strength(params: Sequence[Mapping[str, float]], previous: Sequence[Mapping[str, float] | None]) -> np.ndarray:
    """How much (S,) of the previous step's parameters each step starts from, by their gait_change: none below
    CARRY_OVER_M[0], all from CARRY_OVER_M[1] (smoothly between, so the walk changes smoothly with the input).

    A blended step assumes that its swing foot takes off, and its body arrives, as in its own steady state.
    After a step with other parameters (the top of a flight of stairs, uneven stones) neither holds; the
    previous step's parameters, continued, hold both. So a step starts as the blend at those parameters (at
    the same generic time) and turns into its own over its roll-off and CARRY_OVER_SWING of its swing: a
    blend whose point in parameter space moves over time."""
    lo, hi = CARRY_OVER_M
    change = np.array([-np.inf if b is None else gait_change(a, b) for a, b in zip(params, previous)])
    return smoothstep((change - lo) / (hi - lo))


def carry_over_span(k0: np.ndarray, k1: np.ndarray, k3: np.ndarray) -> np.ndarray:
    """How long (S,) a carried-over step takes to become its own (keytimes K0, K1 and K3 of its clock): its
    roll-off and CARRY_OVER_SWING of its swing."""
    return np.maximum(k1 - k0 + CARRY_OVER_SWING * (k3 - k1), 1e-6)


def pace_agreement(keytimes: np.ndarray, other: np.ndarray) -> np.ndarray:
    """How far (S,) a carry-over may go between blends with keytimes (S, K) and `other` (S, K): 1 while each
    phase between keytimes (heel strike, toe-off, swing foot passing, heel strike) of one lasts at least half
    as long as the other's, 0 where one lasts a quarter or less. Sampled at the same generic time, a blend whose
    double support is a frame long, or whose swing foot passes just after toe-off, would race the other through
    its own phase in that time."""
    ratio = np.ones(len(keytimes))
    for a, b in zip(range(keytimes.shape[1] - 1), range(1, keytimes.shape[1])):
        d, e = keytimes[:, b] - keytimes[:, a], other[:, b] - other[:, a]
        ratio = np.minimum(ratio, np.minimum(d, e) / np.maximum(np.maximum(d, e), 1e-9))
    return smoothstep((ratio - 0.25) / 0.25)


def _too_many_frames(footstep: int | None, frames: int, fps: float, max_frames: int) -> dict:
    field = "footsteps" if footstep is None else "footstep"  # (a live walk names the footstep that passes it)
    return input_error(footstep, field, f"the walk would have {frames} frames at {fps:g} fps, more than the "
                                        f"{max_frames} allowed: send fewer footsteps or ask for a lower fps")


def planned_frame_count(library, plans: Sequence[StepPlan], fps: float) -> int:
    """Frames of the walk made of `plans` (the closing frame included), from the blends' keytimes alone."""
    total = 0.0
    for foot in FEET:
        mine = [p.params for p in plans if p.foot == foot]
        if mine:
            keys = library.step_keytimes(mine, foot) if hasattr(library, "step_keytimes") else \
                library.blend_steps(mine, foot).keytimes
            total += float(np.sum(keys[:, -1] - keys[:, 0]))
    return int(np.ceil(total * fps - 1e-9)) + 1


class PlannedWalk(NamedTuple):
    """Footsteps validated as a whole for a walk at `fps` (by `plan_walk`): parsed, the plan of each step, the terrain
    parsed, and the walk's frame count."""

    footsteps: list[Footstep]
    plans: list[StepPlan]
    terrain: Terrain | None
    fps: float
    strict: bool
    frames: int
    max_frames: int | None


def plan_walk(library, footsteps, *, fps: float = 60.0, strict: bool = False, terrain=None,
              max_frames: int | None = None) -> PlannedWalk:
    """`footsteps` checked as a walk (WalkError lists every problem, and a walk of more than `max_frames`), before
    any of it is synthesised; `iter_walk` and `synthesize_walk` take the result in their place."""
    parsed, plans, terrain = validate_walk(library, footsteps, fps=fps, strict=strict, terrain=terrain)
    frames = planned_frame_count(library, plans, fps)
    if max_frames is not None and frames > max_frames:
        raise WalkError([_too_many_frames(None, frames, fps, max_frames)])
    return PlannedWalk(parsed, plans, terrain, float(fps), bool(strict), frames, max_frames)


# ---------------------------------------------------------------------------------------- output


@dataclass
class WalkChunk:
    """The frames of one step as soon as it is synthesised (`metrics` only on the closing chunk)."""

    footstep: int
    foot: str
    start_frame: int
    root_positions: np.ndarray  # (k, 3)
    rotations: np.ndarray  # (k, J, 4)
    params: dict
    clamped: bool
    step: dict | None = None  # the step's entry of Walk.steps, on the chunk that completes it
    metrics: dict | None = None

    def get(self, key, default=None):
        return getattr(self, key, default)


@dataclass
class Walk:
    motion: Motion
    steps: list[dict]
    metrics: dict
    footsteps: list[dict] = field(default_factory=list)


# ---------------------------------------------------------------------------------------- synthesis


def placed_steps(origin: np.ndarray, yaw_q: np.ndarray, raw_root: np.ndarray, raw_rot: np.ndarray):
    """Poses in their steps' stance frames -> the world: roots (F, 3) turned by their footprint's yaw (F, 4) and
    moved to its position (F, 3); rotations (F, J, 4) with the root joint's turned."""
    root = origin + quat.mul_vec(yaw_q, raw_root)
    rot = raw_rot.copy()
    rot[:, 0] = quat.mul(yaw_q, raw_rot[:, 0])
    return root, rot


def turned_body(rot: np.ndarray, turn: np.ndarray, tops: np.ndarray) -> np.ndarray:
    """Rotations (F, J, 4) with the root joint turned by `turn` (F, 4; about the world's vertical) and the legs'
    top joints `tops` turned back, so the legs and feet stay where they were: the pelvis and all above it turn."""
    out = rot.copy()
    out[:, 0] = quat.mul(turn, rot[:, 0])
    back = quat.mul(quat.inv(out[:, 0]), rot[:, 0])  # the old root's frame in the new one's
    out[:, tops] = quat.mul(back[:, None], rot[:, tops])
    return out


def offset_smoothing(root: np.ndarray, rot: np.ndarray, d_root: np.ndarray, d_rot: np.ndarray, fade: np.ndarray,
                     step: np.ndarray, root_fade: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """SEED §6, M'(t) = f(s)·D + M(t), on frames (F,) of steps `step` (F,): each step's offset D (roots (S, 3),
    rotations (S, 4)) scaled by `fade` (F,; the roots' by `root_fade` (F, 3), axis by axis, where given). Roots (F, 3)
    add f·D; rotations (F, J, 4) are pre-multiplied by exp(f·log D) (= slerp(identity, D, f)), in place, on the frames
    where f > 0 only (exp(0) is the identity)."""
    root = root + (fade[:, None] if root_fade is None else root_fade) * d_root[step]
    log_d = quat.log(quat.align_hemisphere(d_rot, quat.identity()))
    half = np.linalg.norm(log_d, axis=-1)
    axis = log_d / np.where(half > 1e-12, half, 1.0)[..., None]
    fading = np.flatnonzero(fade > 0.0)
    if len(fading):  # exp(f·θu) = (u sin fθ, cos fθ)
        fs, angle = step[fading], fade[fading, None] * half[step[fading]]
        partial = np.concatenate([axis[fs] * np.sin(angle)[..., None], np.cos(angle)[..., None]], axis=-1)
        rot[fading] = quat.mul(partial, rot[fading])
    return root, rot


def root_join_window(d_root: np.ndarray, window: np.ndarray, length: np.ndarray) -> np.ndarray:
    """How long (S,) each step's root offset D (S, 3) takes to fade out: its `window`, or longer, up to its step's
    `length`, where fading |D| in it would add more than MAX_JOIN_SPEED_MS to the body's speed (a smoothstep over w
    is at its steepest 1.5 / w)."""
    return np.clip(1.5 * np.linalg.norm(d_root, axis=-1) / MAX_JOIN_SPEED_MS, window, np.maximum(length, window))


def velocity_ease(s: np.ndarray, window: np.ndarray) -> np.ndarray:
    """g(s) = s·(1 - s/w)² for s in [0, w), else 0 (F,): adding g·E to a step's root adds E to its velocity at its
    start and nothing to its place, nor to its velocity from the window's end on (g(w) = g'(w) = 0)."""
    u = np.clip(s / window, 0.0, 1.0)
    return s * np.square(1.0 - u)


def slope_at_first(t: np.ndarray, f: np.ndarray) -> np.ndarray:
    """d/dt at t[..., 0] of the parabola through three samples: times (..., 3), values (..., 3, D)."""
    t0, t1, t2 = t[..., 0, None], t[..., 1, None], t[..., 2, None]
    return (f[..., 0, :] * (1.0 / (t0 - t1) + 1.0 / (t0 - t2)) + f[..., 1, :] * (t0 - t2) / ((t1 - t0) * (t1 - t2))
            + f[..., 2, :] * (t0 - t1) / ((t2 - t0) * (t2 - t1)))


def root_velocities(rows: BatchRows, root: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Each step's root velocity (S, 3) as it starts and as it ends (edge_slopes of the root's positions)."""
    return edge_slopes(rows, lambda at: root[at], fps, (3,))


def spin_velocities(rows: BatchRows, rot: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Each step's joints' angular velocities (S, J, 3; rotation vectors a second, in each joint's parent's frame)
    as it starts and as it ends (edge_slopes of the rotations from the pose at K0, at K_last)."""
    def turned(at):  # (S, 3, J, 3) rotation vectors from the pose at at[:, 0]
        q = rot[at]
        return quat.to_scaled_axis(quat.mul(q, quat.inv(q[:, :1])))
    return edge_slopes(rows, turned, fps, rot.shape[1:2] + (3,))


def edge_slopes(rows: BatchRows, values, fps: float, shape: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Each step's rate of change (S, *shape) of `values` (rows (S, 3) -> (S, 3, *shape)) as it starts and as it
    ends, from its pose at K0 (K_last; the rows after the frames) and its second and third frames (its last but
    one and but two): at up to PARABOLA_FPS the slope there of the parabola through the three (a chord lags by
    half its length: at 30 fps the walk's corners sped the pelvis up by half as much again), above it the chord to
    the nearer frame (over frames 17 ms apart or less a parabola swings with the kinks of the blend and of the
    lock: at 60 fps rough walks turned a joint at up to 845 deg/s, 726 with chords). From frames made the same whatever the batch (the closing frame left out); NaN
    where a step has fewer than three frames."""
    counts = np.diff(rows.bounds) - (np.arange(len(rows.k0)) == len(rows.k0) - 1) * int(rows.closing)
    has = counts >= 3
    start, end = np.full((len(counts),) + shape, np.nan), np.full((len(counts),) + shape, np.nan)
    if np.any(has):
        first, last = rows.bounds[:-1][has], rows.bounds[:-1][has] + counts[has] - 1
        at_start = np.stack([rows.starts[has], first + 1, first + 2], axis=1)
        at_end = np.stack([rows.ends[has], last - 1, last - 2], axis=1)
        for out, at, key in ((start, at_start, rows.k0), (end, at_end, rows.k3)):
            times = np.concatenate([key[has][:, None], rows.local[at[:, 1:]]], axis=1)
            f = values(at).reshape(len(at), 3, -1)
            if fps <= PARABOLA_FPS:
                out[has] = slope_at_first(times, f).reshape((-1,) + shape)
            else:
                out[has] = ((f[:, 1] - f[:, 0]) / (times[:, 1] - times[:, 0])[:, None]).reshape((-1,) + shape)
    return start, end


@dataclass
class BatchRows:
    """The rows a batch of steps is computed on: its n output frames, then each step's first and last pose
    (at K0 and K_last); for each row its step and the time on that step's clock."""

    n: int
    sidx: np.ndarray  # (n,) the step of each frame
    frames: np.ndarray  # (n,) frame numbers
    local: np.ndarray  # (n,) each frame's time on its step's clock
    k0: np.ndarray  # (S,) keytimes: heel strike (the step's start), toe-off, heel strike (its end)
    k1: np.ndarray
    k3: np.ndarray
    bounds: np.ndarray  # (S + 1,) each step's first frame (from 0), then n
    step: np.ndarray  # (n + 2S,) the step of each row
    time: np.ndarray  # (n + 2S,) each row's time on its step's clock
    starts: np.ndarray  # (S,) the row of each step's first pose
    ends: np.ndarray  # (S,) ... and of its last
    swing_left: np.ndarray  # (S,) which foot swings in each step
    # The frames smoothed and chosen over together: each step's, and the closing frame (the last heel strike) on its
    # own, as `finish` makes it when footsteps come one by one; so a walk fed footstep by footstep, or in batches of
    # any size, gets the frames of one synthesised at once.
    segments: np.ndarray  # (G + 1,) each segment's first frame, then n (steps without frames have none)
    segment: np.ndarray  # (n,) the segment of each frame
    closing: bool  # the last frame is the closing one (the walk's last heel strike)

    @classmethod
    def of(cls, batch: StepBatch, fps: float) -> BatchRows:
        S = len(batch.plans)
        counts = batch.stops - batch.firsts
        sidx = np.repeat(np.arange(S), counts)
        frames = np.arange(batch.firsts[0], batch.stops[-1])
        n = len(frames)
        k0, k1, k3 = (batch.keys[:, i] for i in range(3))
        local = np.clip(k0[sidx] + frames / fps - batch.t_start[sidx], k0[sidx], k3[sidx])
        bounds = np.concatenate([[0], np.cumsum(counts)])
        cuts = bounds[:-1]
        closing = bool(n and local[-1] >= k3[-1] - 1e-9)
        if n > 1 and counts[-1] > 1 and closing:
            cuts = np.append(cuts, n - 1)
        firsts = np.unique(cuts[cuts < n])
        return cls(n, sidx, frames, local, k0, k1, k3, bounds, np.concatenate([sidx, np.repeat(np.arange(S), 2)]),
                   np.concatenate([local, np.stack([k0, k3], axis=1).ravel()]),
                   n + 2 * np.arange(S), n + 2 * np.arange(S) + 1, np.array([p.foot == "left" for p in batch.plans]),
                   np.append(firsts, n), np.searchsorted(firsts, np.arange(n), side="right") - 1, closing)

    @property
    def rolled_off(self) -> np.ndarray:
        """(S,) when on its clock each step's swing foot has rolled off: at toe-off, ROLL_OFF_MIN_S after K0 at the
        earliest (within the step)."""
        return np.minimum(np.maximum(self.k1, self.k0 + ROLL_OFF_MIN_S), self.k3)

    def swings(self, foot: str) -> np.ndarray:
        """(S,) the steps in which `foot` swings (the others it stands in)."""
        return self.swing_left if foot == "left" else ~self.swing_left

    def swinging(self, foot: str) -> np.ndarray:
        """(n,) the frames of steps in which `foot` swings."""
        return self.swings(foot)[self.sidx]


@dataclass
class _BlendedFoot:
    """One foot as a batch's blended steps have it, at every row (see BatchRows), placed in the world."""

    ankle: np.ndarray  # (R, 3)
    rotation: np.ndarray  # (R, 4) tilted onto its footprint's slope while it stands
    height: np.ndarray  # (R,) the standing ankle's height in the step's own frame
    pitch: np.ndarray  # (R,) degrees of its heel-to-toe line from flat standing
    standing: np.ndarray  # (R, 3) the ankle where it belongs standing (standing_ankle)
    own_rotation: np.ndarray  # (R, 4) `rotation` in the step's own frame
    slope: np.ndarray | None  # (R, 2) its stance footprint's slope in the step's own frame (None: all level)


@dataclass
class _Landing:
    """How each step of a batch (S,) moves one foot's blended landing onto its footprint."""

    turn: np.ndarray  # (S, 4) onto the footprint's yaw: the approach's positions
    foot_turn: np.ndarray  # (S, 4) and tilted onto its plane: the foot's rotations
    rotation: np.ndarray  # (S, 4) the foot's rotation at heel strike
    stand: np.ndarray  # (S, 3) the ankle at heel strike, from the footprint
    heel: np.ndarray | None  # (R, 3) the blended heel (sole_heel), placed (with foot locking)
    touchdown: np.ndarray  # (S,) when each step's swing foot comes down (_touchdowns; K3 without foot locking) ...
    slide: np.ndarray  # (S, 3) ... and how far its heel then still goes across the ground


@dataclass
class JoinState:
    """What a walk's next steps continue from: the last step's end pose (root (3,), rotations (J, 4)), per foot
    where it stood at the end of its last stance (ankle, rotation), how far the root is down, and per foot its
    rotation at its last heel strike."""

    end_pose: tuple[np.ndarray, np.ndarray] | None = None
    foot_end: dict = field(default_factory=dict)
    drop: float = 0.0
    land_end: dict = field(default_factory=dict)
    end_velocity: np.ndarray | None = None  # the last step's root velocity as it ended (root_velocities), if known
    end_spin: np.ndarray | None = None  # (B, 3) and its body's joints' angular velocities (spin_velocities), if known


class WalkSynthesizer:
    """Builds a walk one footstep at a time (causal: step i uses footsteps <= i only).

    `add(footstep)` validates it against the previous ones and returns the new step's frames (None for
    footstep 0); `finish()` returns the closing frame and the metrics; `walk()` the whole Walk.
    A footstep that fails validation raises WalkError and leaves the state unchanged.
    """

    def __init__(self, library, *, fps: float = 60.0, foot_locking: bool = True, strict: bool = False,
                 terrain=None, blend_window_s: float = BLEND_WINDOW_S, max_frames: int | None = None):
        self.terrain, errors = walk_settings(fps, terrain)
        if errors:
            raise WalkError(errors)
        self.library = library
        self.skeleton = library.skeleton
        self.fps = float(fps)
        self.foot_locking = bool(foot_locking)
        self.strict = bool(strict)
        self.blend_window_s = float(blend_window_s)
        self.max_frames = None if max_frames is None else int(max_frames)  # a bound on the answer's size
        self.legs = library_legs(library)
        self._varies_width = any(p.name == "lateral_m" for p in library.parameters)
        self._varies_turn = any(p.name == "turn_deg" for p in library.parameters)
        self._leg_tops = leg_tops(self.skeleton, library.rig)
        self._body = np.flatnonzero(~in_subtrees(self.skeleton.parents, self._leg_tops))  # the root and all above the legs
        self.limits = hard_limits(library)
        self.footsteps: list[Footstep] = []
        self._locking = FootLocking(self.skeleton, self.legs, self.fps, self.terrain, self.footsteps)
        self.steps: list[dict] = []
        self.clock = 0.0  # start time of the next step
        self.frame_count = 0
        self.closed = False
        self._state = JoinState()  # what the next step continues from
        self._context = None  # the last step's inputs: `finish` emits its closing frame from them
        self._metrics = None
        self._chunks_root: list[np.ndarray] = []
        self._chunks_rot: list[np.ndarray] = []
        self._frame_info: list[dict] = []
        self._motion = None

    # -------------------------------------------------------------- public
    def add(self, footstep, *, last: bool = False) -> WalkChunk | None:
        if self.closed:
            raise WalkError([input_error(len(self.footsteps), "footstep", "the walk is already finished")])
        index = len(self.footsteps)
        if index >= MAX_FOOTSTEPS:
            raise WalkError([input_error(index, "footstep", f"at most {MAX_FOOTSTEPS} footsteps per walk")])
        fs = parse_footstep(footstep, index, self.terrain)
        if index == 0:
            self.footsteps.append(fs)
            return None
        prev = self.footsteps[-1]
        errors = check_sequence([prev, fs])
        if errors:
            raise WalkError(errors)
        plan, errors = plan_step(self.library, prev, fs, self.limits)
        if self.strict and plan.clamped:
            errors.append(clamp_error(self.library, plan))
        if self.terrain is not None:
            errors.extend(obstacle_errors(self.terrain, [(self.footsteps[max(index - 2, 0)], fs)]))
        if errors:
            raise WalkError(errors)
        return self.add_planned([fs], [plan], last=last)[0]

    def add_planned(self, footsteps: Sequence[Footstep], plans: Sequence[StepPlan], last: bool = False) -> list[WalkChunk]:
        """Append footsteps already checked by `validate_walk` (plans: one per footstep after the first of
        the walk) and synthesise their steps together; one chunk per step. `last` closes the walk."""
        footsteps = list(footsteps)
        known = len(self.footsteps)
        if not self.footsteps:
            self.footsteps.append(footsteps.pop(0))
        self.footsteps.extend(footsteps)
        if not plans:
            return []
        try:
            return self._synthesize(list(plans), last)
        except WalkError:
            del self.footsteps[known:]  # refused (too many frames): the walk stays as it was
            raise

    def finish(self) -> WalkChunk:
        """Close the walk: the frame on the last heel strike (if not yet sent) and the metrics."""
        if len(self.footsteps) < MIN_FOOTSTEPS and not self.closed:
            raise WalkError([input_error(None, "footsteps", f"{len(self.footsteps)} footsteps; a walk needs at least {MIN_FOOTSTEPS}")])
        chunk = None
        if not self.closed:
            chunk = self._closing_frame()
            self.closed = True
        metrics = self.metrics()
        if chunk is None:
            last = self.steps[-1]
            chunk = WalkChunk(last["footstep"], last["foot"], self.frame_count, np.zeros((0, 3)),
                              np.zeros((0, self.skeleton.joint_count, 4)), last["params"], last["clamped"])
        chunk.metrics = metrics
        return chunk

    def motion(self) -> Motion:
        if self._motion is not None and self._motion.frame_count == self.frame_count:
            return self._motion
        root = np.concatenate(self._chunks_root) if self._chunks_root else np.zeros((0, 3))
        rot = np.concatenate(self._chunks_rot) if self._chunks_rot else np.zeros((0, self.skeleton.joint_count, 4))
        motion = Motion(self.skeleton, self.fps, root, rot)
        if self.closed:
            self._motion = motion  # the frames are final
        return motion

    def walk(self) -> Walk:
        if not self.closed:
            self.finish()
        return Walk(self.motion(), [dict(s) for s in self.steps], self.metrics(),
                    [f.to_dict() for f in self.footsteps])

    # -------------------------------------------------------------- steps
    def _synthesize(self, plans: list[StepPlan], last: bool) -> list[WalkChunk]:
        count = len(plans)
        landings = self.footsteps[-count:]
        stances = self.footsteps[-count - 1:-1]
        feet = np.array([p.foot for p in plans])
        # before the first footstep the walker is taken to come along level ground: the first step onto a stair
        # or a slope starts from its level twin, not from a footprint one rise below (in the ground)
        before = self.steps[-1]["params"] if self.steps else ({**plans[0].params, "rise_m": 0.0} if "rise_m" in plans[0].params else None)
        previous = [before] + [p.params for p in plans[:-1]]
        carry = carry_over_strength([p.params for p in plans], previous)
        # per swing foot its steps' blends, then the blends at the parameters their steps start from; each
        # step's place there
        blends, index, toward = {}, np.empty(count, dtype=int), np.full(count, -1)
        for foot in FEET:
            mine = np.flatnonzero(feet == foot)
            if len(mine):
                carried = mine[carry[mine] > 0.0]
                blends[foot] = self.library.blend_steps([plans[i].params for i in mine] + [previous[i] for i in carried], foot)
                index[mine] = np.arange(len(mine))
                toward[carried] = len(mine) + np.arange(len(carried))
        keys = np.empty((count, 3))  # K0, K1, K_last
        for foot, b in blends.items():
            mine = feet == foot
            keys[mine] = b.keytimes[index[mine]][:, [0, 1, -1]]
            carried = np.flatnonzero(mine & (toward >= 0))
            if len(carried):  # the previous parameters' phases must run at about this step's pace
                carry[carried] *= pace_agreement(b.keytimes[index[carried]], b.keytimes[toward[carried]])
        durations = keys[:, 2] - keys[:, 0]
        t_start = self.clock + np.concatenate([[0.0], np.cumsum(durations)[:-1]])
        t_end = t_start + durations
        stops = np.maximum.accumulate(np.maximum(np.ceil(t_end * self.fps - 1e-9).astype(int), self.frame_count))
        firsts = np.concatenate([[self.frame_count], stops[:-1]])
        if last:
            stops[-1] += 1  # the closing frame: heel strike on the last footprint (held if between frames)
        closing = 0 if last else 1  # the closing frame still to come
        if self.max_frames is not None and stops[-1] + closing > self.max_frames:
            s = int(np.argmax(stops + closing > self.max_frames))  # the first step past the bound
            raise WalkError([_too_many_frames(plans[s].footstep, int(stops[-1]) + closing, self.fps, self.max_frames)])
        batch = StepBatch(plans, blends, index, stances, landings, keys, t_start, firsts, stops, toward, carry)
        root_out, rot_out, info, self._state, before_last = self._frames(batch, self._state)
        self._context = (batch.select(count - 1), before_last)
        chunks = []
        # Continuity of the quaternion signs over the whole batch at once (the same signs as step by
        # step, as long as no step is empty: an empty chunk breaks the chain).
        whole = bool(np.all(stops > firsts))
        if whole:
            self._unroll(rot_out)
        self._frame_info.append(info)  # per frame of the batch, for the metrics
        for s, plan in enumerate(plans):
            a, b = firsts[s] - firsts[0], stops[s] - firsts[0]
            self._commit(root_out[a:b], rot_out[a:b], None, unrolled=whole)
            step = {
                "footstep": plan.footstep,
                "foot": plan.foot,
                "start_frame": int(firsts[s]),
                "end_frame": int(stops[s] - 1),  # inclusive; the next step starts at end_frame + 1
                "params": dict(plan.params),
                "clamped": plan.clamped,
                "requested": dict(plan.requested),
                "duration_s": float(durations[s]),
            }
            self.steps.append(step)
            chunks.append(WalkChunk(plan.footstep, plan.foot, int(firsts[s]), self._chunks_root[-1],
                                    self._chunks_rot[-1], dict(plan.params), plan.clamped, step))
        self.frame_count = int(stops[-1])
        self.clock = float(t_end[-1])
        if last:
            self.closed = True
        return chunks

    def _closing_frame(self) -> WalkChunk | None:
        """The frame on the last heel strike, when the walk was fed without `last=True`."""
        if self._context is None:
            return None
        batch, state = self._context
        frame = self.frame_count
        batch = batch.with_frames(frame, frame + 1)
        root_out, rot_out, info, _, _ = self._frames(batch, state, self._state.drop)
        self._commit(root_out, rot_out, info)
        self.frame_count += 1
        step = self.steps[-1]
        step["end_frame"] = frame
        return WalkChunk(step["footstep"], step["foot"], frame, root_out, rot_out, step["params"], step["clamped"], step)

    def _unroll(self, rot_out):
        """Flip quaternion signs in place so they continue from the last committed frame (as quat.unroll
        of the frames after it; the parity of the sign changes so far, without summing over a 4-axis)."""
        if len(rot_out):
            prev = self._chunks_rot[-1][-1] if self._chunks_rot and len(self._chunks_rot[-1]) else None
            d = np.empty(rot_out.shape[:2])
            d[0] = 1.0 if prev is None else np.einsum("jk,jk->j", rot_out[0], prev)
            np.einsum("fjk,fjk->fj", rot_out[1:], rot_out[:-1], out=d[1:])
            flip = np.logical_xor.accumulate(d < 0.0, axis=0)
            rot_out[flip] = -rot_out[flip]

    def _commit(self, root_out, rot_out, info, unrolled=False):
        if not unrolled:
            self._unroll(rot_out)
        self._chunks_root.append(root_out)
        self._chunks_rot.append(rot_out)
        if info is not None:
            self._frame_info.append(info)

    def _frames(self, batch: StepBatch, state: JoinState, drop_before_closing: float | None = None):
        """All frames of a batch of consecutive steps: blended, placed, offset-smoothed, feet locked.

        Vectorised over the frames of every step in the batch; per-step quantities are gathered per frame.
        Returns roots (n, 3), rotations (n, J, 4), per-frame bookkeeping, the state after the batch and the
        state after all its steps but the last (from which that step's closing frame is made again).
        `drop_before_closing`: how far the root was down in the frame before a closing frame made on its own (by
        default the state's, that of the frame before the batch).
        """
        rows = BatchRows.of(batch, self.fps)
        n, sidx = rows.n, rows.sidx
        raw_root, raw_rot = self._blend(batch, rows)
        yaw_q = quat.from_yaw(np.array([f.yaw for f in batch.stances]))[rows.step]
        origin = np.array([f.position for f in batch.stances])[rows.step]
        root, rot = placed_steps(origin, yaw_q, raw_root, raw_rot)
        feet = self._blended_feet(batch, rows, raw_root, raw_rot, origin, yaw_q)
        landings = self._landings(batch, rows, feet, raw_rot)
        clamp = None
        if self.foot_locking:
            if not self._varies_turn:
                rot = turned_body(rot, self._body_turns(batch, landings)[rows.step], self._leg_tops)
            clamp = self._locking.footprint_offsets(
                batch, None if self._varies_width else self._landing_across(batch, rows, feet, landings))
        if clamp is not None and clamp.any():
            # a clamped step's body goes on toward its footprints (before its joins are smoothed)
            root = root + self._locking.body_shift(rows, clamp, rows.step, rows.time)
        # Offset smoothing (SEED §6): M'(t) = f(s)·D + M(t), D = previous step's last pose - this one's first.
        window = np.maximum(np.minimum(self.blend_window_s, rows.k3 - rows.k0), 1e-6)
        fade_in = 1.0 - smoothstep((rows.local - rows.k0[sidx]) / window[sidx])
        end = (root[rows.starts[0]], rot[rows.starts[0]]) if state.end_pose is None else state.end_pose
        prev_root = np.concatenate([[end[0]], root[rows.ends[:-1]]])
        prev_rot = np.concatenate([[end[1]], rot[rows.ends[:-1]]])
        d_root = prev_root - root[rows.starts]
        root_fade = None
        if self.foot_locking:  # (without it the feet go with the body: the longer a fade, the longer they slide)
            joining = root_join_window(d_root * [1.0, 0.0, 1.0], window, rows.k3 - rows.k0)
            across = 1.0 - smoothstep((rows.local - rows.k0[sidx]) / joining[sidx])
            root_fade = np.stack([across, fade_in, across], axis=-1)  # (up and down as the joints: see MAX_JOIN_SPEED_MS)
        spin_ends = np.full((len(batch.plans), len(self._body), 3), np.nan)
        if self.foot_locking:  # (from the steps as blended: the smoothing below turns their frames in place)
            spin_starts, spin_ends = spin_velocities(rows, rot[:, self._body], self.fps)
        root_out, rot_out = offset_smoothing(root[:n], rot[:n], d_root, quat.mul(prev_rot, quat.inv(rot[rows.starts])),
                                             fade_in, sidx, root_fade)
        # With foot locking the root's velocity is made continuous too (a slower step into a faster one had the
        # pelvis jump from 0.74 to 1.31 m/s in a frame): E = the previous step's last velocity - this one's first,
        # eased out over the step (velocity_ease; over the blend window the joints turned faster). Without
        # locking the feet go with the body, and the footprints were missed by twice as much.
        ends_at = np.full((len(batch.plans), 3), np.nan)
        if self.foot_locking:
            starts_at, ends_at = root_velocities(rows, root, self.fps)
            before = np.full(3, np.nan) if state.end_velocity is None else state.end_velocity
            gap = np.concatenate([[before], ends_at[:-1]]) - starts_at
            gap[np.isnan(gap)] = 0.0
            length = np.maximum(rows.k3 - rows.k0, 1e-6)
            root_out += velocity_ease(rows.local - rows.k0[sidx], length[sidx])[:, None] * gap[sidx]
            # and the turning speed of every joint but the legs' (the lock's), over the blend window: where two
            # steps of a capture met, the arms' speed jumped by 55-65 deg/s in a frame (joined in place, not in speed)
            before = np.full(spin_ends.shape[1:], np.nan) if state.end_spin is None else state.end_spin
            spin_gap = np.concatenate([[before], spin_ends[:-1]]) - spin_starts
            spin_gap[np.isnan(spin_gap)] = 0.0
            ease = velocity_ease(rows.local - rows.k0[sidx], window[sidx])
            easing = np.flatnonzero(ease > 0.0)
            spin = quat.from_scaled_axis(ease[easing, None, None] * spin_gap[sidx[easing]])
            rot_out[easing[:, None], self._body] = quat.mul(spin, rot_out[easing[:, None], self._body])

        # 0 at K0, 1 from K1 on (ROLL_OFF_MIN_S at the least): the heel strike's roll-down, the other foot's roll-off
        roll_in = smoothstep((rows.local - rows.k0[sidx]) / np.maximum(rows.rolled_off - rows.k0, 1e-6)[sidx])
        for foot in self.legs:
            feet[foot] = self._rolled_down(rows, foot, feet[foot], landings[foot].rotation, state.land_end.get(foot),
                                           raw_rot, origin, yaw_q, 1.0 - roll_in)
        w_off, w_on, w_down = self._lock_fades(batch, rows, feet, landings)
        weight = {foot: np.where(rows.swinging(foot), np.clip(w_off + w_on, 0.0, 1.0), 1.0) for foot in FEET}
        info = self._bookkeeping(batch, rows, feet, weight, w_on)
        S = len(batch.plans)
        before_last = state if S == 1 else JoinState(
            (root[rows.ends[-2]], rot[rows.ends[-2]]),
            {f: (feet[f].standing[rows.ends[-2]], feet[f].rotation[rows.ends[-2]]) for f in FEET},
            state.drop,
            {**state.land_end, batch.plans[-2].foot: landings[batch.plans[-2].foot].rotation[-2]},
            ends_at[-2],
            spin_ends[-2],
        )
        drop = np.zeros(n)
        if self.foot_locking and n:
            rot_out, info["missing"], drop, carried = self._locking.lock(
                batch, rows, feet, landings, state, root_out, rot_out, weight, w_off, w_on, w_down, roll_in, fade_in, raw_rot, clamp,
                state.drop if drop_before_closing is None else drop_before_closing)
            if S > 1:
                before_last.drop = float(carried[S - 1])
        else:
            info["missing"] = {f: np.zeros(n) for f in FEET}
        after = JoinState(
            (root[rows.ends[-1]].copy(), rot[rows.ends[-1]].copy()),
            {**state.foot_end, **self._foot_ends(rows, feet)},
            float(drop[-1]) if n else state.drop,  # through steps without frames the drop carries on
            {**state.land_end, batch.plans[-1].foot: landings[batch.plans[-1].foot].rotation[-1]},
            ends_at[-1],
            spin_ends[-1],
        )
        return root_out, rot_out, info, after, before_last

    def _blend(self, batch: StepBatch, rows: BatchRows) -> tuple[np.ndarray, np.ndarray]:
        """The blended poses at every row, on each step's own clock and in its stance footprint's frame.

        A step starts from the previous step's parameters where they differ, turning into its own by
        CARRY_OVER_SWING of its swing (carry_over_strength)."""
        k0, k1, k3 = rows.k0, rows.k1, rows.k3
        raw_root = np.empty((rows.step.size, 3))
        raw_rot = np.empty((rows.step.size, self.skeleton.joint_count, 4))
        span = carry_over_span(k0, k1, k3)
        share = batch.carry[rows.step] * (1.0 - smoothstep((rows.time - k0[rows.step]) / span[rows.step]))
        for foot, blends in batch.blends.items():
            mine = np.flatnonzero(rows.swing_left[rows.step] == (foot == "left"))
            own, toward = batch.index[rows.step[mine]], batch.toward[rows.step[mine]]
            if np.any(share[mine] > 0.0):  # (rows without a share are their own step's alone, as in any batch)
                toward = np.where((toward >= 0) & (share[mine] > 0.0), toward, own)
                # with foot locking the root carries over on its own (a free walk's stance foot would go where its
                # root takes it): its knots are sampled in the same call, from the same gathers
                carried, knots = self._root_knots(batch, rows.step[mine]) if self.foot_locking else ([], None)
                if len(carried):
                    own, times = np.concatenate([own, knots[0]]), np.concatenate([rows.time[mine], knots[1]])
                    toward, shares = np.concatenate([toward, knots[2]]), np.concatenate([share[mine], knots[3]])
                else:
                    times, shares = rows.time[mine], share[mine]
                root, rot = blends.sample(own, times, toward, shares)
                raw_root[mine], raw_rot[mine] = root[:len(mine)], rot[:len(mine)]
                if len(carried):
                    raw_root[mine] += self._root_carry(batch, rows, mine, share[mine], carried, root[len(mine):], blends)
            else:
                raw_root[mine], raw_rot[mine] = blends.sample(own, rows.time[mine])
        return raw_root, raw_rot

    def _root_knots(self, batch, step) -> tuple[np.ndarray, tuple | None]:
        """The carried steps among `step` (each row's) and the rows to sample for their roots' own carry-over
        (_root_carry): own step, time, toward step and share (0 and 1 in turn) at each knot: the step's start,
        ROOT_RATE_S after it, and ROOT_CARRY_KNOTS times through the step."""
        carried = np.unique(step[(batch.toward[step] >= 0) & (batch.carry[step] > 0.0)])
        if not len(carried):
            return carried, None
        k0, span = _start_and_length(batch, carried)
        offsets = np.concatenate([np.zeros((len(carried), 1)), np.full((len(carried), 1), ROOT_RATE_S),
                                  np.linspace(0.0, 1.0, ROOT_CARRY_KNOTS)[None, :] * span[:, None]], axis=1)
        m = offsets.shape[1]
        return carried, (np.repeat(batch.index[carried], 2 * m), np.repeat((k0[:, None] + offsets).ravel(), 2),
                         np.repeat(batch.toward[carried], 2 * m), np.tile([0.0, 1.0], len(carried) * m))

    def _root_carry(self, batch, rows, mine, share, carried, knot_roots, blends) -> np.ndarray:
        """What (R, 3) to add to the blended root at rows `mine` so that it carries over on its own: it leaves
        where the previous step's parameters have it, at their speed, and meets the step's own path, at its speed,
        at the step's end (a cubic Hermite on the difference), instead of by the pose's share (R,). A longer
        step's pelvis starts farther behind its stance foot and goes faster: pulled onto it within a third of a
        second, it slowed from 0.94 to 0.57 m/s before it sped up to 1.43. `knot_roots`: the roots sampled at
        the `carried` steps' knots (_root_knots); `blends`: the StepBlends sampled."""
        step = rows.step[mine]
        out = np.zeros((len(step), 3))
        k0, span = _start_and_length(batch, carried)
        apart = (knot_roots[1::2] - knot_roots[::2]).reshape(len(carried), -1, 3)  # the two blends' roots apart
        gap, rate, track = apart[:, 0], (apart[:, 1] - apart[:, 0]) / ROOT_RATE_S, apart[:, 2:]
        at = np.searchsorted(carried, step)
        has = (at < len(carried)) & (carried[np.minimum(at, len(carried) - 1)] == step)
        rows_at, which = np.flatnonzero(has), at[has]
        u = np.clip((rows.time[mine][rows_at] - k0[which]) / span[which], 0.0, 1.0)
        x = u * (ROOT_CARRY_KNOTS - 1)
        i = np.minimum(x.astype(int), ROOT_CARRY_KNOTS - 2)
        f = (x - i)[:, None]
        mixed = track[which, i] * (1.0 - f) + track[which, i + 1] * f  # what the pose's share put in
        u = u[:, None]
        hermite = (2 * u**3 - 3 * u**2 + 1) * gap[which] + (u**3 - 2 * u**2 + u) * span[which, None] * rate[which]
        out[rows_at] = batch.carry[step[rows_at], None] * hermite - share[rows_at, None] * mixed
        # The height keeps the pose's share (a longer step's lower pelvis is its pose, not its way), but where
        # that share would raise or lower the pelvis faster than humans do, it goes its own way as well
        pose_span = carry_over_span(k0, batch.keys[carried, 1], k0 + span)
        knot_t = np.linspace(0.0, 1.0, ROOT_CARRY_KNOTS)[None, :] * span[:, None]
        pose_height = batch.carry[carried, None] * (1.0 - smoothstep(knot_t / pose_span[:, None])) * track[..., 1]
        rising = np.abs(np.diff(pose_height, axis=1)).max(axis=1) / (span / (ROOT_CARRY_KNOTS - 1))
        lo, hi = CARRIED_RISE_MS
        own_way = smoothstep((rising - lo) / (hi - lo))[which]
        out[:, 1] = 0.0
        going = np.flatnonzero(own_way > 0.0)
        if len(going):  # (rarely: the pose's share of the height taken out exactly, not as between the knots)
            at, own = rows_at[going], batch.index[step[rows_at[going]]]
            times, toward = rows.time[mine][at], batch.toward[step[at]]
            shared = (blends.sample(own, times, toward, np.ones(len(at)))[0] - blends.sample(own, times)[0])[:, 1]
            out[at, 1] = own_way[going] * (batch.carry[step[at]] * hermite[going, 1] - share[at] * shared)
        return out

    def _blended_feet(self, batch, rows: BatchRows, raw_root, raw_rot, origin, yaw_q) -> dict[str, _BlendedFoot]:
        """Each foot as the blended steps have it, placed. A standing foot on a slope is tilted onto its
        footprint's plane (about the ankle): the minimal rotation from +Y to the plane's normal, and the
        plane's slope, both in the step's own frame."""
        raw_fk = legs_transforms(self.skeleton, self.legs, raw_root, raw_rot)
        stance_slope = np.array([f.slope for f in batch.stances])[rows.step]  # (rows, 2), world
        feet = {}
        for foot, leg in self.legs.items():
            grot, gpos = raw_fk[foot]
            a = gpos[leg.ankle]
            on_it = ~rows.swings(foot)[rows.step]
            r = self._on_footprint_yaw(leg, grot[leg.ankle], on_it, rows)
            sloped = np.flatnonzero(on_it & np.any(stance_slope != 0.0, axis=1))
            slope = None
            if len(sloped):
                tilt, s_raw = plane_tilt(stance_slope[sloped], yaw_q[sloped])
                r = r.copy()
                r[sloped] = quat.mul(tilt, r[sloped])
                slope = np.zeros((len(r), 2))
                slope[sloped] = s_raw
            stand, toe = standing_ankle(leg, self.skeleton, r, raw_rot[:, leg.toe], with_toe=True, slope=slope)
            feet[foot] = _BlendedFoot(origin + quat.mul_vec(yaw_q, a), quat.mul(yaw_q, r), stand[:, 1],
                                      pitch_deg(toe, slope) - leg.flat_pitch_deg, origin + quat.mul_vec(yaw_q, stand),
                                      r, slope)
        return feet

    def _on_footprint_yaw(self, leg, rotation, on_it, rows: BatchRows) -> np.ndarray:
        """A standing foot's rotation (rows, 4, in the step's own frame) turned about the vertical onto its footprint's
        yaw (the frame's +Z, by its toe's direction, as a landing is turned) until PLANTED_YAW_SWING of the swing,
        then less and less, to none at the step's end: its heel rising, it pivots on its ball as blended, and it
        leaves as blended. Two steps' poses mixed (a carry-over between unlike steps) turned a flat foot by up to
        3.8° on its footprint and back."""
        toe = rotate_fixed(rotation, self.skeleton.offsets[leg.toe])
        swing = np.maximum(rows.k3 - rows.k1, 1e-6)[rows.step]
        hold = (rows.k1 + PLANTED_YAW_SWING * (rows.k3 - rows.k1))[rows.step]
        keep = np.where(on_it, 1.0 - smoothstep((rows.time - hold) / ((1.0 - PLANTED_YAW_SWING) * swing)), 0.0)
        return quat.mul(quat.from_yaw(-keep * np.arctan2(toe[:, 0], toe[:, 2])), rotation)

    def _landings(self, batch, rows: BatchRows, feet, raw_rot) -> dict[str, _Landing]:
        """Per foot, the corrections that turn each blended landing onto its footprint's yaw (and tilt it onto
        its plane); at heel strike the ankle stands over the footprint, its lowest contact point on the plane.
        (`turn` carries the approach's positions, `foot_turn` its rotations: only the foot tilts, the path it
        comes along does not.)"""
        yaw_q = quat.from_yaw(np.array([f.yaw for f in batch.landings]))
        slope = np.array([f.slope for f in batch.landings])
        sloped = np.flatnonzero(np.any(slope != 0.0, axis=1))
        tilt = slope_tilt(slope[sloped]) if len(sloped) else None
        out = {}
        for foot, leg in self.legs.items():
            end_rot = feet[foot].rotation[rows.ends]
            toe_dir = rotate_fixed(end_rot, self.skeleton.offsets[leg.toe])
            turn = foot_turn = quat.mul(yaw_q, quat.inv(quat.from_yaw(np.arctan2(toe_dir[:, 0], toe_dir[:, 2]))))
            if len(sloped):
                foot_turn = turn.copy()
                foot_turn[sloped] = quat.mul(tilt, turn[sloped])
            rotation = quat.mul(foot_turn, end_rot)
            stand = standing_ankle(leg, self.skeleton, rotation, raw_rot[rows.ends, leg.toe],
                                   slope=slope if len(sloped) else None)
            heel = feet[foot].ankle + sole_heel(leg, self.skeleton, feet[foot].rotation) if self.foot_locking else None
            out[foot] = _Landing(turn, foot_turn, rotation, stand, heel, rows.k3, np.zeros((len(rows.k3), 3)))
        if self.foot_locking:  # (a free walk's feet go with its body: only the lock holds a heel where it lands)
            swing_heel = np.where(rows.swing_left[rows.step][:, None], out["left"].heel, out["right"].heel)
            touchdown, slide = self._touchdowns(rows, swing_heel)
            for landing in out.values():
                landing.touchdown, landing.slide = touchdown, slide
        return out

    def _body_turns(self, batch, landings) -> np.ndarray:
        """(S, 4) how far each step's body (pelvis and up: turned_body) turns from its blend's, in a library that
        does not vary the turn (its steps turn as its capture's did): half the way its swing foot is turned onto
        the footprint it lands on, so the body heads between its two footprints as the blend's does between its own
        feet. Feet captured toeing out 6.5 deg and footprints given straight ahead turned each step's body 6.5 deg
        one way and the next one's the other: the head swung 30 deg from side to side at 180 deg/s. (A library that
        varies the turn is left as it is: where its turn is clamped, the legs' twist takes the rest, and with the
        body turned they passed closer.)"""
        swing = np.array([landings[plan.foot].turn[s] for s, plan in enumerate(batch.plans)])
        return quat.from_yaw(0.5 * np.angle(np.exp(1j * quat.yaw_of(swing))))

    def _landing_across(self, batch, rows: BatchRows, feet, landings) -> np.ndarray:
        """(S,) how far each step's landing footprint lies across the step, toward its swing foot's side, from where
        its blend lands the foot (in the stance footprint's frame)."""
        gap = np.array([f.position for f in batch.landings]) - np.where(
            rows.swing_left[:, None], feet["left"].ankle[rows.ends] - landings["left"].stand,
            feet["right"].ankle[rows.ends] - landings["right"].stand)
        side = quat.mul_vec(quat.from_yaw(np.array([f.yaw for f in batch.stances])), np.array([1.0, 0.0, 0.0]))
        return np.where(rows.swing_left, 1.0, -1.0) * np.sum(gap * side, axis=-1)

    def _rolled_down(self, rows: BatchRows, foot: str, blended: _BlendedFoot, land_rot, land_before, raw_rot, origin, yaw_q,
                     roll_down) -> _BlendedFoot:
        """At heel strike a standing foot starts from its landing's own rotation (`land_rot` (S, 4): the batch's
        landings; `land_before`: the one before them, if any), fading to the new step's during the roll-down
        (K0..K1, `roll_down` 1 -> 0), so the foot does not snap between two blends' poses. `origin` and `yaw_q`
        (rows): the stance footprints' positions and yaws."""
        leg, sidx, starts = self.legs[foot], rows.sidx, rows.starts
        yaw_s = yaw_q[starts]
        prev = np.concatenate([[blended.rotation[starts[0]] if land_before is None else land_before], land_rot[:-1]])
        d = quat.mul(prev, quat.inv(blended.rotation[starts]))
        d_raw = quat.align_hemisphere(quat.mul(quat.inv(yaw_s), quat.mul(d, yaw_s)), quat.identity())
        f = np.where(rows.swings(foot)[sidx], 0.0, roll_down)
        at = np.flatnonzero(f > 0)  # elsewhere f = 0 leaves the foot as blended
        if not len(at):
            return blended
        r2 = quat.mul(quat.exp(f[at, None] * quat.log(d_raw)[sidx[at]]), blended.own_rotation[at])
        slope = None if blended.slope is None else blended.slope[at]
        stand_raw, toe = standing_ankle(leg, self.skeleton, r2, raw_rot[at, leg.toe], with_toe=True, slope=slope)
        standing, rotation, pitch = blended.standing.copy(), blended.rotation.copy(), blended.pitch.copy()
        standing[at] = origin[at] + quat.mul_vec(yaw_q[at], stand_raw)
        rotation[at] = quat.mul(yaw_q[at], r2)
        pitch[at] = pitch_deg(toe, slope) - leg.flat_pitch_deg
        return replace(blended, standing=standing, rotation=rotation, pitch=pitch)

    def _lock_fades(self, batch, rows: BatchRows, feet, landings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The swing foot's lock weights (n,): fading out after toe-off (over LOCK_RELEASE_S) and in before its
        blended heel comes down (_Landing.touchdown; heel strike at the latest), over LOCK_FADE_S or longer for a
        large landing correction (a step far outside the library's domain), without overlapping the release; and
        the fade in as it would end at heel strike, by which swing feet let go of their lift over the ground
        (ended at touchdown, a foot held over a stair's edge dropped 15 cm in two frames)."""
        k1, k3, sidx = rows.k1, rows.k3, rows.sidx
        land_pos = np.array([f.position for f in batch.landings])
        gap, touchdown = np.zeros(len(batch.plans)), k3.copy()
        for foot in FEET:
            mine = rows.swings(foot)
            gap[mine] = np.linalg.norm((land_pos + landings[foot].stand - feet[foot].ankle[rows.ends])[mine], axis=-1)
            touchdown[mine] = landings[foot].touchdown[mine]
        release = np.maximum(np.minimum(LOCK_RELEASE_S, 0.6 * (k3 - k1)), 1e-6)
        fade = np.maximum(np.maximum(np.minimum(LOCK_FADE_S, 0.3 * (k3 - k1)),
                                     np.minimum(gap / LANDING_CORRECTION_M_S, 0.4 * (k3 - k1))), 1e-6)
        shortest = np.maximum(np.minimum(LOCK_FADE_S, 0.3 * (k3 - k1)), gap / LANDING_FASTEST_M_S)
        done = np.clip(touchdown, np.minimum(k1 + release + shortest, k3), k3)
        w_off = 1.0 - smoothstep((rows.local - k1[sidx]) / release[sidx])
        w_down = smoothstep((rows.local - (k3 - fade)[sidx]) / fade[sidx])
        fade = np.maximum(np.minimum(fade, done - k1 - release), 1e-6)
        w_on = smoothstep((rows.local - (done - fade)[sidx]) / fade[sidx])
        return w_off, w_on, w_down

    @staticmethod
    def _touchdowns(rows: BatchRows, heel) -> tuple[np.ndarray, np.ndarray]:
        """When (S,), on each step's clock, its swing foot's blended heel (R, 3: each row's swing foot's) first comes
        down after its highest, within TOUCHDOWN_M over where it is at K3 and slower than TOUCHDOWN_M_S across the
        ground (at a frame; K3 if never); and how far (S, 3) it then still goes across the ground."""
        out, way = rows.k3.copy(), np.zeros((len(rows.k3), 3))
        # each swing's frames from toe-off, then its step's last pose (the frames are in order of time)
        at = np.concatenate([np.flatnonzero(rows.local >= rows.k1[rows.sidx]), rows.ends])
        at = at[np.argsort(2 * rows.step[at] + (at >= rows.n), kind="stable")]
        step, heel = rows.step[at], heel[at]
        first = np.flatnonzero(np.concatenate([[True], step[1:] != step[:-1]]))
        last = np.append(first[1:], len(at)) - 1  # (each swing's last pose)
        group = np.repeat(np.arange(len(first)), last - first + 1)
        height = heel[:, 1] - heel[last, 1][group]
        speed = np.full(len(at), np.inf)  # across the ground, from the row before in the same step
        gone = np.linalg.norm(np.diff(heel[:, [0, 2]], axis=0), axis=-1) / np.maximum(np.diff(rows.time[at]), 1e-9)
        speed[1:] = np.where(step[1:] == step[:-1], gone, np.inf)
        # after its highest: a running maximum per swing (swings set apart by more than any height)
        shifted = height + (2.0 * np.abs(height).max(initial=1.0) + 1.0) * group
        down = np.flatnonzero((np.maximum.accumulate(shifted) >= np.maximum.reduceat(shifted, first)[group])
                              & (height <= TOUCHDOWN_M) & (speed <= TOUCHDOWN_M_S) & (at < rows.n))
        down = down[np.concatenate([[True], group[down][1:] != group[down][:-1]])] if len(down) else down
        out[step[down]] = rows.time[at[down]]
        way[step[down]] = (heel[down] - heel[last[group[down]]]) * [1.0, 0.0, 1.0]
        return out, way

    def _bookkeeping(self, batch, rows: BatchRows, feet, weight, w_on) -> dict:
        """Per frame, for the metrics: the footstep being made, and per foot which footprint it stands on (-1:
        none), whether flat, its lock weight and its phase (an index into walkmetrics.PHASES)."""
        sidx, local, n = rows.sidx, rows.local, rows.n
        info = {"footstep": np.array([p.footstep for p in batch.plans])[sidx], "on": {}, "flat": {}, "weight": {},
                "phase": {}}
        stance_index = np.array([f.index for f in batch.stances])[sidx]
        land_index = np.array([f.index for f in batch.landings])[sidx]
        rolling = local <= rows.k1[sidx]
        landed = local >= rows.k3[sidx] - 1e-9
        for foot in FEET:
            swing_f = rows.swinging(foot)
            height, pitch = feet[foot].height, feet[foot].pitch
            low_y = np.full(len(batch.plans), np.inf)
            np.minimum.at(low_y, rows.step, height)
            flat = (height[:n] <= low_y[sidx] + FLAT_TOLERANCE_M) & (np.abs(pitch[:n]) <= FLAT_PITCH_DEG)
            info["on"][foot] = np.where(swing_f, np.where(rolling, land_index - 2, np.where(landed, land_index, -1)), stance_index)
            info["flat"][foot] = ~swing_f & flat
            info["weight"][foot] = weight[foot]
            info["phase"][foot] = np.where(swing_f, np.select([rolling, w_on > 0.0], [2, 3], 0), 1)
        return info

    def _foot_ends(self, rows: BatchRows, feet) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Where each foot stood (ankle, rotation) at the end of the batch's last step it stood in."""
        out = {}
        for foot in FEET:
            stood = np.flatnonzero(~rows.swings(foot))
            if len(stood):
                out[foot] = (feet[foot].standing[rows.ends[stood[-1]]], feet[foot].rotation[rows.ends[stood[-1]]])
        return out

    # -------------------------------------------------------------- metrics
    def metrics(self) -> dict:
        """Metrics of the frames so far (computed once when the walk is closed)."""
        if self.closed:
            if self._metrics is None:
                self._metrics = self._measure()
            return self._metrics
        return self._measure()

    def _measure(self) -> dict:
        return walk_metrics(self.motion(), self.footsteps, self.steps, self.legs, self._frame_info,
                            foot_locking=self.foot_locking, terrain=self.terrain)


def _start_and_length(batch: StepBatch, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The `steps`' K0 and their length K_last - K0 (at least 1 µs) on their own clocks."""
    return batch.keys[steps, 0], np.maximum(batch.keys[steps, 2] - batch.keys[steps, 0], 1e-6)


@dataclass
class StepBatch:
    """Consecutive steps synthesised together: plans, blends, footprints, keytimes, clock, frame ranges."""

    plans: list
    blends: dict  # swing foot -> StepBlends of its steps
    index: np.ndarray  # (S,) each step's place in its foot's StepBlends
    stances: list
    landings: list
    keys: np.ndarray  # (S, 3) K0, K1, K_last
    t_start: np.ndarray  # (S,)
    firsts: np.ndarray  # (S,) first frame of each step
    stops: np.ndarray  # (S,) one past its last frame
    toward: np.ndarray  # (S,) where in its foot's StepBlends the blend at the previous step's parameters is (-1: none)
    carry: np.ndarray  # (S,) how much of the previous step's parameters each step starts from (carry_over_strength)

    def select(self, s: int) -> StepBatch:
        return StepBatch(self.plans[s:s + 1], self.blends, self.index[s:s + 1], self.stances[s:s + 1], self.landings[s:s + 1],
                      self.keys[s:s + 1], self.t_start[s:s + 1], self.firsts[s:s + 1], self.stops[s:s + 1], self.toward[s:s + 1],
                      self.carry[s:s + 1])

    def with_frames(self, first: int, stop: int) -> StepBatch:
        return StepBatch(self.plans, self.blends, self.index, self.stances, self.landings, self.keys, self.t_start,
                      np.array([first]), np.array([stop]), self.toward, self.carry)


# ---------------------------------------------------------------------------------------- entry points


class WalkStream(Iterator[WalkChunk]):
    """Chunks of a walk, one per step, as each is synthesised; the last chunk carries the metrics.

    A list of footsteps is validated as a whole when the stream is made (every error at once; or beforehand, by
    `plan_walk`, whose PlannedWalk then stands for the footsteps, fps, strict and terrain) and synthesised in
    batches of BATCH_STEPS steps, or, with `first_chunk_soon`, of 1, 2, 4, ... steps (the first frames leave after
    one step's work, the rest nearly as fast as in one batch). Any other iterable
    (e.g. footsteps arriving live) is validated and synthesised footstep by footstep as it is consumed.
    """

    def __init__(self, library, footsteps, *, fps=None, foot_locking=True, strict=None, terrain=None,
                 first_chunk_soon=False, **options):
        if isinstance(footsteps, PlannedWalk):
            if fps is not None or strict is not None or terrain is not None:
                raise ValueError("a planned walk has its fps, strict and terrain already")
            planned = footsteps
            options.setdefault("max_frames", planned.max_frames)
        elif isinstance(footsteps, (str, bytes, Mapping)) or not isinstance(footsteps, Iterable):
            raise WalkError([input_error(None, "footsteps", "must be a list of footsteps")])
        elif isinstance(footsteps, Sequence):
            planned = plan_walk(library, footsteps, fps=60.0 if fps is None else fps, strict=bool(strict),
                                terrain=terrain, max_frames=options.get("max_frames"))
        else:
            self.synthesizer = WalkSynthesizer(library, fps=60.0 if fps is None else fps, foot_locking=foot_locking,
                                               strict=bool(strict), terrain=terrain, **options)
            self._chunks = self._live(footsteps)
            return
        self.synthesizer = WalkSynthesizer(library, fps=planned.fps, foot_locking=foot_locking, strict=planned.strict,
                                           terrain=planned.terrain, **options)
        limit = self.synthesizer.max_frames
        if limit is not None and planned.frames > limit:  # refused before any frame is made (a stream must not break off)
            raise WalkError([_too_many_frames(None, planned.frames, planned.fps, limit)])
        self._chunks = self._planned(planned.footsteps, planned.plans, 1 if first_chunk_soon else BATCH_STEPS)

    def _planned(self, parsed, plans, size: int):
        """Batches of `size` steps, doubling up to BATCH_STEPS (the same frames whatever the batches)."""
        synth = self.synthesizer
        a = 0
        while a < len(plans):
            b = min(a + size, len(plans))
            yield from synth.add_planned(parsed[(0 if a == 0 else a + 1):b + 1], plans[a:b], last=b == len(plans))
            a, size = b, min(2 * size, BATCH_STEPS)
        yield synth.finish()

    def _live(self, footsteps):
        synth = self.synthesizer
        for raw in footsteps:
            chunk = synth.add(raw)
            if chunk is not None:
                yield chunk
        yield synth.finish()

    def __next__(self) -> WalkChunk:
        return next(self._chunks)

    def walk(self) -> Walk:
        for _ in self:
            pass
        return self.synthesizer.walk()


def iter_walk(library, footsteps, *, fps=None, foot_locking=True, strict=None, terrain=None,
              first_chunk_soon=False, **options) -> WalkStream:
    """Per-step chunks of the walk along `footsteps` (see WalkStream; fps 60 and strict off unless given); input errors
    raise WalkError here."""
    return WalkStream(library, footsteps, fps=fps, foot_locking=foot_locking, strict=strict, terrain=terrain,
                      first_chunk_soon=first_chunk_soon, **options)


def synthesize_walk(library, footsteps, *, fps=None, foot_locking=True, strict=None, terrain=None, **options) -> Walk:
    """The whole walk along `footsteps` (built by consuming `iter_walk`)."""
    return iter_walk(library, footsteps, fps=fps, foot_locking=foot_locking, strict=strict, terrain=terrain,
                     **options).walk()
