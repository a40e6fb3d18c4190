"""Helpers for the walk tests: a library-like adapter over the procedural generator (the true step for any
parameters), course loading, and measurements taken from output frames by forward kinematics."""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from engine.blend import StepBlends
from engine.kinematics import forward_kinematics

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@dataclass
class Spec:
    name: str
    unit: str
    min: float
    max: float
    typical: float


class TrueStep:
    def __init__(self, motion, keytimes):
        self.motion, self.keytimes = motion, np.asarray(keytimes, dtype=float)

    @property
    def duration(self):
        return float(self.keytimes[-1] - self.keytimes[0])

    def sample(self, times):
        root, rot, _ = self.motion.sample(np.atleast_1d(times))
        return root, rot


class ProceduralSteps:
    """Library-like: blend(params, foot) is the generator's true step (no interpolation error)."""

    def __init__(self, fps: float = 120.0):
        from engine.procedural import ANKLE_HEIGHT, HUMANOID_RIG, humanoid_skeleton

        self.skeleton = humanoid_skeleton()
        self.rig = dict(HUMANOID_RIG)
        self.ankle_height = ANKLE_HEIGHT
        self.feet = {f: {"ankle": self.rig[f"{f}_ankle"], "toe": self.rig[f"{f}_toe"]} for f in ("left", "right")}
        self.parameters = [
            Spec("forward_m", "m", 0.3, 0.9, 0.7),
            Spec("lateral_m", "m", 0.05, 0.35, 0.12),
            Spec("rise_m", "m", -0.3, 0.3, 0.0),
            Spec("turn_deg", "deg", -45.0, 45.0, 0.0),
        ]
        self.fps = fps

    def clamp(self, params):
        out, clamped = {}, False
        for s in self.parameters:
            v = float(params.get(s.name, s.typical))
            c = min(max(v, s.min), s.max)
            clamped |= c != v
            out[s.name] = c
        return out, clamped

    def blend(self, params, foot, exact=False):
        key = tuple(round(float(params.get(s.name, s.typical)), 9) for s in self.parameters)
        return _true_step(key, foot, self.fps)

    def blend_steps(self, params, foot):
        return StepBlends.of([self.blend(p, foot) for p in params])


@lru_cache(maxsize=4096)
def _true_step(key, foot, fps):
    from engine.procedural import generate_step

    params = dict(zip(("forward_m", "lateral_m", "rise_m", "turn_deg"), key))
    return TrueStep(*generate_step(params, foot, fps))


def load_course(name: str) -> dict:
    return json.loads((EXAMPLES / f"{name}.json").read_text())


def course_names() -> list[str]:
    return sorted(p.stem for p in EXAMPLES.glob("*.json"))


def global_positions(motion) -> np.ndarray:
    return forward_kinematics(motion.skeleton.parents, motion.local_positions(), motion.rotations)[1]


def rolloff_slides(walk, legs, rise: float = 0.001) -> tuple[list[float], list[float]]:
    """How far (m) each rolling-off foot's ball and toe tip slide over the ground, from the frames: per step whose
    foot leaves a footprint, the largest horizontal move from its step's first frame while the point stays within
    `rise` of its height there (the ball until the heel has lifted it, the tip until toe-off)."""
    from engine import quat

    grot, gpos = walk.motion.global_transforms()
    balls, tips = [], []
    for s in walk.steps:
        if s["footstep"] < 2:  # the first step's foot comes from no footprint
            continue
        leg, frames = legs[s["foot"]], np.arange(s["start_frame"], s["end_frame"] + 1)
        ball = gpos[frames, leg.ankle] + quat.mul_vec(grot[frames, leg.ankle], leg.ball_local)
        tip = gpos[frames, leg.toe] + quat.mul_vec(grot[frames, leg.toe], leg.toe_tip)
        for point, out in ((ball, balls), (tip, tips)):
            up = np.flatnonzero(np.abs(point[:, 1] - point[0, 1]) > rise)
            on = point[: up[0] if len(up) else len(point)]
            out.append(float(np.linalg.norm((on - on[0])[:, [0, 2]], axis=-1).max()))
    return balls, tips


def landing_slides(walk, legs, rise: float = 0.001) -> np.ndarray:
    """How far (m) each landing foot's heel (its rearmost sole point) moves over the ground, from the frames: per step,
    the largest horizontal move to its last frame from the first frame its heel is within `rise` of its height there."""
    from engine.feet import sole_points

    grot, gpos = walk.motion.global_transforms()
    out = []
    for s in walk.steps[1:]:
        leg, frames = legs[s["foot"]], np.arange(s["start_frame"], s["end_frame"] + 1)
        heel = gpos[frames, leg.ankle] + sole_points(leg, walk.motion.skeleton, grot[frames, leg.ankle],
                                                     walk.motion.rotations[frames, leg.toe])[:, 0]
        on = heel[np.flatnonzero(heel[:, 1] <= heel[-1, 1] + rise)[0]:]
        out.append(float(np.linalg.norm((on - on[-1])[:, [0, 2]], axis=-1).max()))
    return np.array(out)


def rising_landings(walk, legs, rise: float = 0.1, last_s: float = 0.15) -> np.ndarray:
    """Per step landing `rise` (m) or more above its stance footprint, from the frames over its last `last_s` seconds
    down to heel strike: how far (m) its ankle goes above where it then stands, and how fast (m/s) it comes down
    at most; (L, 2)."""
    heights = walk.motion.global_positions()[..., 1]
    out = []
    for s in walk.steps:
        if s["requested"]["rise_m"] >= rise:
            end = s["end_frame"]
            last = heights[max(end - int(last_s * walk.motion.fps), s["start_frame"]): end + 1, legs[s["foot"]].ankle]
            out.append((last.max() - last[-1], -np.diff(last).min() * walk.motion.fps))
    return np.array(out).reshape(-1, 2)


def pelvis_sway(walk) -> float:
    """How far (m) the pelvis goes from side to side (along x), from the walk's third step to the one before its last."""
    return float(np.ptp(walk.motion.root_positions[walk.steps[2]["start_frame"]:walk.steps[-2]["end_frame"], 0]))


def swing_gaps(walk, legs, air: float = 0.04, samples: int = 41) -> tuple[float, float]:
    """The closest the swing foot's sole (heel to toe tip) comes to the standing foot's sole, and the swing shin
    (ankle to knee) to the standing shin, while the swing foot is in the air (every sole point over `air` above
    both footprints' heights: not where it leaves or lands on its footprints, which may lie closer), from the
    frames: each as lines, measured by sampling `samples` points along each."""
    from engine import quat
    from engine.gait import other_foot

    grot, gpos = walk.motion.global_transforms()
    u = np.linspace(0.0, 1.0, samples)[:, None]

    def line(a, b):  # (F, samples, 3)
        return a[:, None] + u[None] * (b - a)[:, None]

    def gap(p, q):
        return np.sqrt(((p[:, :, None] - q[:, None]) ** 2).sum(-1)).min(axis=(1, 2))

    feet, shins = [np.inf], [np.inf]
    heights = [f["position"][1] for f in walk.footsteps]
    for s in walk.steps:
        i, frames = s["footstep"], np.arange(s["start_frame"], s["end_frame"] + 1)
        swing, stand = legs[s["foot"]], legs[other_foot(s["foot"])]
        soles = {}
        for leg in (swing, stand):
            heel = gpos[frames, leg.ankle] + quat.mul_vec(grot[frames, leg.ankle], leg.heel_local)
            tip = gpos[frames, leg.toe] + quat.mul_vec(grot[frames, leg.toe], leg.toe_tip)
            soles[leg.foot] = line(heel, tip)
        floor = max(heights[i], heights[i - 2] if i >= 2 else heights[i])
        up = soles[swing.foot][..., 1].min(axis=1) > floor + air
        if not up.any():
            continue
        f = frames[up]
        feet.append(float(gap(soles[swing.foot][up], soles[stand.foot][up]).min()))
        shins.append(float(gap(line(gpos[f, swing.ankle], gpos[f, swing.knee]), line(gpos[f, stand.ankle], gpos[f, stand.knee])).min()))
    return min(feet), min(shins)


@pytest.fixture(scope="session")
def library(default_library):
    """The built-in default library (built once per session by the shared fixture)."""
    return default_library


def turning_on_the_spot(count: int = 10, turn_deg: float = 45.0) -> list[dict]:
    """Footsteps turning `turn_deg` a footstep about one point, 0.2 m apart: every step at the default library's
    corner (0.3 m forward, the turn clamped to 45 degrees inward)."""
    steps = []
    for i in range(count):
        yaw, side = np.radians(turn_deg * i), (0.1 if i % 2 == 0 else -0.1)
        steps.append({"foot": "left" if i % 2 == 0 else "right", "yaw_deg": turn_deg * i,
                      "position": [side * float(np.cos(yaw)), 0.0, -side * float(np.sin(yaw))]})
    return steps


def crossing_over(by: float, count: int = 10, step_m: float = 0.65) -> list[dict]:
    """Footprints `step_m` apart, each `by` past the line the walk follows on the other foot's side (0: in one line; less: apart)."""
    return [{"foot": "left" if i % 2 == 0 else "right", "position": [-by if i % 2 == 0 else by, 0.0, step_m * i],
             "yaw_deg": 0.0} for i in range(count)]


def turning_back(footsteps: int, count: int = 12) -> list[dict]:
    """A walk (0.65 m steps, 0.2 m wide) that turns back over `footsteps` footsteps 0.2 m apart, then walks away."""
    pos, yaw, out = np.zeros(2), 0.0, []
    for i in range(count):
        side = 0.1 if i % 2 == 0 else -0.1
        x, z = pos + side * np.array([np.cos(yaw), -np.sin(yaw)])
        out.append({"foot": "left" if i % 2 == 0 else "right", "position": [float(x), 0.0, float(z)], "yaw_deg": float(np.degrees(yaw))})
        turning = 4 <= i < 4 + footsteps
        turn = np.radians(180.0 / footsteps) if turning else 0.0
        heading = yaw + 0.5 * turn
        yaw += turn
        pos = pos + (0.2 if turning else 0.65) * np.array([np.sin(heading), np.cos(heading)])
    return out


def rough_course(seed: int) -> tuple[list[dict], float]:
    """8 footsteps rising or falling up to 0.25 m a step, turning up to 30 degrees, 0.3-0.9 m long and 6-34 cm
    wide, at 30, 60 or 120 fps."""
    rng = np.random.default_rng(seed)
    pos, yaw, y, steps = np.zeros(2), 0.0, 0.0, []
    for i in range(8):
        foot = "left" if i % 2 == 0 else "right"
        left = np.array([np.cos(yaw), -np.sin(yaw)])
        x, z = pos + (1.0 if foot == "left" else -1.0) * rng.uniform(0.03, 0.17) * left
        steps.append({"foot": foot, "position": [float(x), float(y), float(z)], "yaw_deg": float(np.degrees(yaw))})
        yaw += np.radians(rng.uniform(-30, 30))
        y += rng.uniform(-0.25, 0.25)
        pos = pos + rng.uniform(0.3, 0.9) * np.array([np.sin(yaw), np.cos(yaw)])
    return steps, float(rng.choice([30.0, 60.0, 120.0]))


def stairs_course(tread, riser, count, down=False, cell=0.02, on=None):
    """Level, then `count` stairs with footprints at the treads' centres (the toes reach the next riser on
    treads under ~0.35 m), or `on` past each riser going up, then level again; reversed to go down (a
    footprint then lies `on` before the riser ahead)."""
    first = 1.3
    zs = np.arange(-1.0, first + count * tread + 3.0, cell)
    level = np.clip(np.floor((zs - first) / tread) + 1, 0, count) * (zs >= first)
    z = [0.0, 0.65] + [first + k * tread + (0.5 * tread if on is None else on) for k in range(count)]
    z += [z[-1] + 0.6, z[-1] + 1.2]
    if down:  # the same course mirrored along z
        level, z = level[::-1], sorted(zs[0] + zs[-1] - v for v in z)
    heights = np.repeat((riser * level)[:, None], 42, axis=1)
    steps = [{"foot": "left" if i % 2 == 0 else "right", "position": [0.1 if i % 2 == 0 else -0.1, None, float(v)],
              "yaw_deg": 0.0} for i, v in enumerate(z)]
    return steps, {"heightfield": {"origin": [-0.4, -1.0], "cell_m": cell, "heights": heights.tolist()}}


def wall_course(height, gap, side="take-off", thickness=0.12, cell=0.02):
    """Eight level footprints 0.7 m apart with a wall `height` tall and `thickness` thick across the way between
    footprints 3 and 4: `gap` ahead of footprint 3's toe tip (17 cm ahead of its ankle; side "take-off") or behind
    footprint 4's heel (9 cm behind its ankle; side "landing"). Height 0.15 m or so is a kerb."""
    start = 2.1 + 0.17 + gap if side == "take-off" else 2.8 - 0.09 - gap - thickness
    zs = np.arange(-1.0, 6.01, cell)
    heights = np.where((zs >= start) & (zs < start + thickness), height, 0.0)[:, None].repeat(52, axis=1)
    steps = [{"foot": "left" if i % 2 == 0 else "right", "position": [0.1 if i % 2 == 0 else -0.1, None, 0.7 * i],
              "yaw_deg": 0.0} for i in range(8)]
    return steps, {"heightfield": {"origin": [-0.5, -1.0], "cell_m": cell, "heights": heights.tolist()}}
