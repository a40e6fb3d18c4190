"""Procedural walking steps on the built-in humanoid, for any step parameters and either foot."""

# Every pose is evaluated from time arrays on a virtual steady-state walk (the same step repeated,
# mirrored foot to foot), so the end of a step is the start of the next one with the same parameters.

from __future__ import annotations

import hashlib
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicHermiteSpline
from scipy.ndimage import gaussian_filter1d, maximum_filter1d

from . import quat
from .cachefile import save_npz
from .easing import smoothstep
from .gait import STEP_PARAMETERS, FlatFoot, other_foot
from .humanoid import (
    ANKLE_HEIGHT,
    BALL_POINT,
    HEEL_POINT,
    HIP_DROP,
    HIP_WIDTH,
    HUMANOID_RIG,
    SHIN_LENGTH,
    THIGH_LENGTH,
    TOE_JOINT,
    TOE_TIP,
    humanoid_skeleton,
)
from .kinematics import forward_kinematics, two_bone_ik_local
from .motion import Motion

__all__ = [
    "ANKLE_HEIGHT",
    "DEFAULT_GRID",
    "HUMANOID_FLAT_FOOT",
    "HUMANOID_RIG",
    "TYPICAL_PARAMS",
    "StepParameterError",
    "default_examples",
    "default_library",
    "generate_step",
    "humanoid_skeleton",
    "interpolation_error",
    "knee_cycle",
    "step_checks",
    "step_duration",
    "step_transform",
]

TYPICAL_PARAMS = {"forward_m": 0.7, "lateral_m": 0.12, "rise_m": 0.0, "turn_deg": 0.0}

# Phases of one foot's cycle, in units of the step duration: contact from heel strike (0) to toe-off
# (1 + TOE_OFF), flight until the next heel strike (2).
FOOT_FLAT = 0.2  # heel strike roll-down done: foot flat
HEEL_OFF = 0.65  # heel rises in terminal stance (a third into the cycle), before the other foot lands
HEEL_RISE_POWER = 3  # heel pitch grows as x**power over heel-off..toe-off: slowly until the other heel strikes
MID_STANCE = 0.5  # pelvis over the stance foot
TOE_OFF = 0.2  # K1 of the next step: 20 % into the step, end of double support
FLIGHT = 1.0 - TOE_OFF
PASS_SHARE = 0.05  # K2 (the swing foot passing the stance foot) at least this share of the flight from either end

TOE_TIP_POINT = TOE_JOINT + TOE_TIP  # toe tip relative to the ankle with the toe joint straight
# The flat foot for the walking measure: a heel strike is measured where the foot rolls flat about its heel.
HUMANOID_FLAT_FOOT = FlatFoot(float(np.arctan2(TOE_JOINT[1], TOE_JOINT[2])), float(-HEEL_POINT[2]))

# Knee flexion (degrees) the pelvis height and the swing keep to: never straighter than MIN_KNEE in stance
# (a straight knee is the singular pose where small ankle moves make fast knee turns), HEEL_STRIKE_KNEE
# when the heel lands, TOE_OFF_KNEE at toe-off after PRE_SWING (step fractions) of flexing, FLIGHT_KNEE in
# mid-swing.
MIN_KNEE = 10.0
HEEL_STRIKE_KNEE = 15.0
TOE_OFF_KNEE = 25.0
PRE_SWING = 0.4
FLIGHT_KNEE = 20.0
ANKLE_RANGE = (-35.0, 45.0)  # ankle flexion (dorsiflexion negative) the swing foot keeps to, degrees


def _reach(knee_deg: float) -> float:
    """Hip-to-ankle distance of the humanoid's leg with the knee bent `knee_deg`."""
    return float(np.sqrt(THIGH_LENGTH**2 + SHIN_LENGTH**2 + 2 * THIGH_LENGTH * SHIN_LENGTH * np.cos(np.radians(knee_deg))))


MAX_REACH = _reach(MIN_KNEE)
STANCE_REACH = _reach(9.0)  # hip to ankle at mid-stance, before the pelvis drops
ARM_DOWN = np.radians(80.0)  # arms hang 10° away from the body


class StepParameterError(ValueError):
    """Step parameters that are unknown, not finite, or a foot that is neither 'left' nor 'right'."""


def _params(params: Mapping[str, float]) -> dict[str, float]:
    unknown = set(params) - set(STEP_PARAMETERS)
    if unknown:
        raise StepParameterError(f"unknown step parameter(s) {sorted(unknown)}; known: {list(STEP_PARAMETERS)}")
    out = dict(TYPICAL_PARAMS)
    for name, value in params.items():
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise StepParameterError(f"{name} must be a number, got {value!r}") from None
        if not np.isfinite(v):
            raise StepParameterError(f"{name} must be finite, got {value!r}")
        out[name] = v
    if abs(out["turn_deg"]) >= 120.0:
        raise StepParameterError(f"turn_deg must lie within ±120°, got {out['turn_deg']:g}")
    return out


def _smooth_relu(x, width: float):
    return 0.5 * (x + np.sqrt(np.square(x) + width * width))



def step_duration(params: Mapping[str, float]) -> float:
    """Seconds from heel strike to heel strike: about 0.5-0.6 s on level ground (cadence 100-120 steps/min),
    longer for longer, wider and turning steps, and clearly longer on stairs (up or down)."""
    p = _params(params)
    length = np.clip(p["forward_m"], 0.0, 1.2)
    return float(
        0.47
        + 0.15 * length
        + 0.08 * abs(p["lateral_m"] - TYPICAL_PARAMS["lateral_m"])
        + 1.5 * abs(p["rise_m"])
        + 0.1 * min(abs(p["turn_deg"]), 90.0) / 45.0
    )


def step_transform(params: Mapping[str, float], foot: str) -> tuple[np.ndarray, float]:
    """Landing footprint (position (3,), yaw radians) in the stance footprint's frame for swing `foot`."""
    p = _params(params)
    out = 1.0 if other_foot(other_foot(foot)) == "left" else -1.0  # validates the name
    return np.array([out * p["lateral_m"], p["rise_m"], p["forward_m"]]), out * np.radians(p["turn_deg"])


def _rotate_y(yaw, v):
    c, s = np.cos(yaw), np.sin(yaw)
    v = np.asarray(v, dtype=float)
    return np.stack([c * v[..., 0] + s * v[..., 2], v[..., 1], -s * v[..., 0] + c * v[..., 2]], axis=-1)


def _compose(a, b):
    return a[0] + _rotate_y(a[1], b[0]), a[1] + b[1]


def _inverse(a):
    return -_rotate_y(-a[1], a[0]), -a[1]


def _virtual_footprints(params: dict, foot: str) -> dict[int, tuple[np.ndarray, float]]:
    """Footprints j = -3..3 of the steady-state walk, j = 0 the stance footprint (origin), j = 1 the landing."""
    t_swing = step_transform(params, foot)  # from a stance-foot footprint to the next swing-foot footprint
    t_stance = step_transform(params, other_foot(foot))
    prints = {0: (np.zeros(3), 0.0)}
    for j in (1, 2, 3):
        prints[j] = _compose(prints[j - 1], t_swing if j % 2 else t_stance)
    for j in (-1, -2, -3):
        prints[j] = _compose(prints[j + 1], _inverse(t_stance if j % 2 else t_swing))
    return prints


@dataclass(frozen=True)
class _Style:
    """Scalars of one step derived from its parameters (angles in radians, lengths in metres)."""

    duration: float
    heel_strike_pitch: float  # foot pitch at heel strike (negative = toe up)
    toe_off_pitch: float  # heel-up pitch at toe-off
    clearance: float  # swing foot's lowest point above the higher ground, at the swing's peak
    peak_at: float  # fraction of the flight where the swing foot is highest
    bob: float  # pelvis vertical excursion, peak to peak
    sway: float  # pelvis shift toward the stance foot at mid-stance
    pelvis_yaw: float
    pelvis_roll: float
    lean: float
    head_pitch: float
    arm_swing: float
    elbow: float

    @classmethod
    def of(cls, p: dict) -> _Style:
        length = float(np.clip(p["forward_m"], 0.0, 1.2))
        rise = p["rise_m"]
        speed = np.clip(length / 0.7, 0.3, 1.4)
        # Styles change piecewise-linearly with the rise (kink smoothed at level ground), so that blends
        # between a library's rise levels stay close to the true steps.
        up = float(np.clip(_smooth_relu(rise, 0.02) / 0.3, 0.0, 1.0))
        down = float(np.clip(_smooth_relu(-rise, 0.02) / 0.3, 0.0, 1.0))
        level = 1.0 - up - down
        hs = -np.radians(6.0 + 14.0 * np.clip((length - 0.2) / 0.7, 0.0, 1.0)) * level
        hs += np.radians(8.0) * down  # stepping down lands on the forefoot
        return cls(
            duration=step_duration(p),
            heel_strike_pitch=float(hs),
            toe_off_pitch=float(np.radians(38.0 + 22.0 * np.clip(length / 0.9, 0.0, 1.0))),
            clearance=0.035 + 0.12 * abs(rise),
            peak_at=float(0.5 - 0.05 * (up - down)),
            bob=float(0.02 * speed * level),
            sway=0.012 + 0.08 * float(np.clip(p["lateral_m"], 0.0, 0.5)),
            pelvis_yaw=float(np.radians(4.5) * speed),
            pelvis_roll=float(np.radians(4.0)),
            lean=float(np.radians(3.0 + 3.0 * (speed - 1.0) + 13.5 * up)),
            head_pitch=float(np.radians(6.0 + 9.0 * down + 3.0 * up)),
            arm_swing=float(np.radians(18.0) * speed * (1.0 - 0.5 * (up + down))),
            elbow=float(np.radians(20.0 + 10.0 * speed)),  # GAIT.md: 20-40 deg, more at faster speeds
        )


def _rot_x(angle):
    angle = np.asarray(angle, dtype=float)
    return quat.from_axis_angle(np.broadcast_to([1.0, 0.0, 0.0], angle.shape + (3,)), angle)


def _rot_z(angle):
    angle = np.asarray(angle, dtype=float)
    return quat.from_axis_angle(np.broadcast_to([0.0, 0.0, 1.0], angle.shape + (3,)), angle)


def _pitch_point(pitch, point):
    """Foot-local `point` (3,) rotated by the foot's pitch (about its +X) -> (..., 3)."""
    c, s = np.cos(pitch)[..., None], np.sin(pitch)[..., None]
    y, z = point[1], point[2]
    return np.concatenate([np.full(c.shape, point[0]), y * c - z * s, y * s + z * c], axis=-1)


def _roll_down(x):
    """Share of the heel-strike pitch rolled off at x in [0, 1] of the roll-down: 0 to 1, leaving at slope 1 (the
    ankle goes on at the speed it landed with) and arriving flat at slope 0."""
    x = np.clip(x, 0.0, 1.0)
    return x + x * x - x * x * x


def _contact_pitch(c, style: _Style):
    """Foot pitch during contact phase c in [0, 1 + TOE_OFF]: roll-down, flat, heel-off."""
    roll = style.heel_strike_pitch * (1.0 - _roll_down(c / FOOT_FLAT))
    x = np.clip((c - HEEL_OFF) / (1.0 + TOE_OFF - HEEL_OFF), 0.0, 1.0)
    heel = style.toe_off_pitch * x**HEEL_RISE_POWER
    return np.where(c < HEEL_OFF, roll, heel)


def _contact_ankle(c, style: _Style, extra=None):
    """Ankle in its footprint's frame during contact: rolling down about the heel (fixed where the flat
    foot's heel rests) after a heel strike, or over the footprint after a forefoot landing (lowest point on
    the ground); then rotating about the ball (toe flat) after heel-off, the heel raised by `extra` pitch
    (>= 0 in effect) where given."""
    pitch = _contact_pitch(c, style)
    if extra is not None:
        pitch = np.where(c >= HEEL_OFF, np.maximum(pitch + extra, 0.0), pitch)
    heel = _pitch_point(pitch, HEEL_POINT)
    forefoot = np.maximum(-heel[..., 1], -_pitch_point(pitch, TOE_TIP_POINT)[..., 1])
    forefoot = np.stack([np.zeros_like(pitch), forefoot, np.zeros_like(pitch)], axis=-1)
    rolling = np.where((pitch < 0.0)[..., None], HEEL_POINT * [1.0, 0.0, 1.0] - heel, forefoot)
    toe_ground = np.array([0.0, TOE_JOINT[1] + ANKLE_HEIGHT, TOE_JOINT[2]])  # the toe joint stays put
    pivot = toe_ground - _pitch_point(pitch, TOE_JOINT)
    return np.where((c < HEEL_OFF)[..., None], rolling, pivot), pitch


def _lowest_offset(pitch, toe_bend):
    """Height of the foot's lowest point (heel, ball, toe tip) below the ankle for pitch and toe bend."""
    heel = _pitch_point(pitch, HEEL_POINT)[..., 1]
    ball = _pitch_point(pitch, BALL_POINT)[..., 1]
    toe_joint = _pitch_point(pitch, TOE_JOINT)
    tip = toe_joint[..., 1] + _pitch_point(pitch + toe_bend, TOE_TIP)[..., 1]
    return -np.minimum(np.minimum(heel, ball), tip)


def _foot_track(tau, start, end, style: _Style, pitch_offset=None):
    """Ankle position (T, 3), foot pitch, foot yaw and toe bend (T,) for a foot whose contact at
    footprint `start` begins at tau = 0, flies at tau in [1 + TOE_OFF, 2) and lands on `end` at tau = 2."""
    tau = np.asarray(tau, dtype=float)
    (pa, ya), (pb, yb) = start, end
    offset = (lambda x: np.zeros_like(np.asarray(x, dtype=float))) if pitch_offset is None else pitch_offset
    a_local, a_pitch = _contact_ankle(np.minimum(tau, 1.0 + TOE_OFF), style, offset(np.minimum(tau, 1.0 + TOE_OFF)))
    b_local, b_pitch = _contact_ankle(np.maximum(tau - 2.0, 0.0), style)
    a_ankle = pa + _rotate_y(ya, a_local)
    b_ankle = pb + _rotate_y(yb, b_local)
    toe_a = np.where(tau >= HEEL_OFF, -a_pitch, 0.0)

    # Flight: Hermite curves from the toe-off state to the heel-strike state.
    h = 1e-4
    off_tau = np.array([1.0 + TOE_OFF - h, 1.0 + TOE_OFF])
    p1l, p1h = _contact_ankle(off_tau, style, offset(off_tau))[0]
    pitch1 = _contact_ankle(off_tau, style, offset(off_tau))[1]
    ankle1 = pa + _rotate_y(ya, p1h)
    vel1 = _rotate_y(ya, (p1h - p1l) / h) * FLIGHT  # per unit of flight fraction
    ankle3 = pb + _rotate_y(yb, _contact_ankle(np.array(0.0), style)[0])
    u = np.clip((tau - 1.0 - TOE_OFF) / FLIGHT, 0.0, 1.0)
    knots = np.array([0.0, 1.0])
    # The ankle arrives as it goes on rolling down about the heel (so the heel itself lands at rest): its speed
    # does not jump at the strike, and neither does the knee's.
    on_tau = np.array([0.0, h])
    p3l, p3h = _contact_ankle(on_tau, style)[0]
    vel3 = _rotate_y(yb, (p3h - p3l) / h) * FLIGHT
    horiz = CubicHermiteSpline(knots, np.stack([ankle1, ankle3]), np.stack([vel1, vel3]))(u)

    # Keep the swing ankle clear of the stance ankle (at the origin) where the feet pass, on the swing foot's
    # own side: +X, left of the travel (a step's flight is the left foot's; right steps are its mirror image).
    # A sharp outward turn's chord can run on the stance foot's other side, and pushing it further that way
    # swung the foot through the stance leg.
    d = ankle3[[0, 2]] - ankle1[[0, 2]]
    normal = np.array([d[1], -d[0]]) / max(np.linalg.norm(d), 1e-9)
    sep = float(np.dot(ankle1[[0, 2]], normal))  # how far the chord passes on that side (< 0: on the other)
    bulge = _smooth_relu(0.11 - sep, 0.02) * np.sin(np.pi * u) ** 2
    horiz[:, 0] += bulge * normal[0]
    horiz[:, 2] += bulge * normal[1]

    pitch_curve = CubicHermiteSpline(
        [0.0, 0.5, 1.0],
        [style.toe_off_pitch, np.radians(5.0), style.heel_strike_pitch],
        [HEEL_RISE_POWER * style.toe_off_pitch / (1.0 - HEEL_OFF + TOE_OFF) * FLIGHT, -np.radians(60.0),
         -style.heel_strike_pitch / FOOT_FLAT * FLIGHT],  # turning on as the roll-down does
    )
    flight_pitch = pitch_curve(u)
    # The ankle kept within its range (see _left_step): the toe-off offset fades out over the first
    # half of the flight, the flight's own offsets (zero at heel strike) add on.
    toe_off_extra = float(pitch1[1] - _contact_pitch(np.array(1.0 + TOE_OFF), style))
    flight_pitch = flight_pitch + toe_off_extra * (1.0 - smoothstep(u / 0.5)) + offset(tau) * (u > 0.0)
    toe_hold = 1.0 - smoothstep(u / 0.7)  # the toe stays level while it is near the ground
    flight_toe = -flight_pitch * toe_hold

    # Vertical: rise from toe-off to the peak (lowest foot point `clearance` above the higher ground),
    # then down to the heel strike; the peak comes early on climbs and late on descents.
    upk = style.peak_at
    pitch_pk = float(pitch_curve(upk))
    pitch_pk += toe_off_extra * (1.0 - float(smoothstep(upk / 0.5))) + float(offset(np.array(1.0 + TOE_OFF + FLIGHT * upk)))
    toe_pk = -pitch_pk * (1.0 - smoothstep(upk / 0.7))
    y_peak = max(pa[1], pb[1]) + style.clearance + float(_lowest_offset(np.array(pitch_pk), np.array(toe_pk)))
    y_peak = max(y_peak, ankle1[1] + 0.02)
    vert = CubicHermiteSpline([0.0, upk, 1.0], [ankle1[1], y_peak, ankle3[1]], [vel1[1], 0.0, vel3[1]])(u)
    # Safety lift where the pitched foot would graze the ground (take-off ground first, landing ground
    # later): its lowest point kept at least 1.5 cm over it (1 cm left the toe skimming the floor at 2.5 mm in
    # walks just after toe-off), fading in after toe-off and out before the heel strike.
    floor = pa[1] + (pb[1] - pa[1]) * smoothstep((u - 0.3) / 0.4)
    graze = floor + _lowest_offset(flight_pitch, flight_toe) - vert
    fade = smoothstep(u / 0.1) * smoothstep((1.0 - u) / 0.1)
    vert = vert + fade * _soft_clearance(graze + 0.015, 0.01)
    flight_ankle = np.stack([horiz[:, 0], vert, horiz[:, 2]], axis=-1)
    flight_yaw = ya + (np.angle(np.exp(1j * (yb - ya)))) * smoothstep(u)

    in_a = tau < 1.0 + TOE_OFF
    in_b = tau >= 2.0
    ankle = np.where(in_a[:, None], a_ankle, np.where(in_b[:, None], b_ankle, flight_ankle))
    pitch = np.where(in_a, a_pitch, np.where(in_b, b_pitch, flight_pitch))
    yaw = np.where(in_a, ya, np.where(in_b, yb, flight_yaw))
    toe = np.where(in_a, toe_a, np.where(in_b, 0.0, flight_toe))
    return ankle, pitch, yaw, toe


def _flight_pass_fraction(start, end, style: _Style) -> float:
    """Fraction of the flight at which the swing ankle passes the stance ankle (z = 0), along its path, kept
    within PASS_SHARE of either end of the flight.

    A short step turning inward leaves with its foot level with the stance foot or ahead of it: it has passed
    at toe-off, or before, and its K2 comes PASS_SHARE into the flight, next to its neighbours' that pass just
    after toe-off. (Such a step's K2 was put half-way: at 0.3 m turning 45° inward the foot passed 3 % into the
    flight at 0.2 m wide and had passed at 0.25 m; blended between them, the toe-off to passing phase lasted
    10 ms and the ankle turned at 1,000°/s.)"""
    tau = 1.0 + TOE_OFF + FLIGHT * np.linspace(0.0, 1.0, 201)
    z = _foot_track(tau, start, end, style)[0][:, 2]
    u = np.linspace(0.0, 1.0, 201)
    crossing = np.flatnonzero((z[:-1] < 0.0) & (z[1:] >= 0.0))
    if z[0] >= 0.0:
        passed = 0.0
    elif crossing.size == 0:  # never level with the stance foot: it passes (if at all) as it lands
        passed = 1.0
    else:
        i = int(crossing[0])
        passed = float(u[i] + (u[i + 1] - u[i]) * (-z[i]) / (z[i + 1] - z[i]))
    return float(np.clip(passed, PASS_SHARE, 1.0 - PASS_SHARE))


def _catmull_rom(points: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Uniform Catmull-Rom through `points` (N, ...) at knot positions s (T,) in [1, N-2]."""
    i = np.clip(np.floor(s).astype(int), 1, len(points) - 3)
    f = (s - i)[:, None]
    p0, p1, p2, p3 = points[i - 1], points[i], points[i + 1], points[i + 2]
    m1, m2 = 0.5 * (p2 - p0), 0.5 * (p3 - p1)
    f2, f3 = f * f, f * f * f
    return (2 * f3 - 3 * f2 + 1) * p1 + (f3 - 2 * f2 + f) * m1 + (-2 * f3 + 3 * f2) * p2 + (f3 - f2) * m2


def _soft_clearance(d: np.ndarray, width: float = 0.015) -> np.ndarray:
    """>= max(0, d), exactly 0 for d <= -width, d for d >= width, a quadratic blend between (C1)."""
    ramp = np.square(d + width) / (4.0 * width)
    return np.where(d <= -width, 0.0, np.where(d >= width, d, ramp))


def _contact_reach(tau: np.ndarray) -> np.ndarray:
    """Longest hip-ankle distance allowed at a foot's cycle phase: knee >= MIN_KNEE in stance, rising to
    TOE_OFF_KNEE at toe-off (pre-swing knee flexion), back to MIN_KNEE over the flight (the landing's own
    knee, HEEL_STRIKE_KNEE, is met by the double-support dip)."""
    tau = np.asarray(tau, dtype=float)
    x = smoothstep((tau - (1.0 + TOE_OFF - PRE_SWING)) / PRE_SWING)
    x = np.where(tau > 1.0 + TOE_OFF, 1.0 - smoothstep((tau - 1.0 - TOE_OFF) / FLIGHT), x)
    knee = np.radians(MIN_KNEE + (TOE_OFF_KNEE - MIN_KNEE) * x)
    return np.sqrt(THIGH_LENGTH**2 + SHIN_LENGTH**2 + 2 * THIGH_LENGTH * SHIN_LENGTH * np.cos(knee))


def _periodic_envelope(x: np.ndarray, reach: float = 0.1, sigma: float = 0.05) -> np.ndarray:
    """A smooth curve >= x over one period (x[-1] repeats x[0]): running max over ±reach of the period,
    then Gaussian smoothing (sigma, fraction of the period), both wrapping around. Steady-state steps
    repeat with this period, so the result joins smoothly onto the next step."""
    n = x.size - 1
    if n < 4:
        return x
    cyc = x[:-1]
    width = 2 * int(np.ceil(reach * n)) + 1
    env = maximum_filter1d(cyc, size=width, mode="wrap")
    env = gaussian_filter1d(env, sigma * n, mode="wrap")
    env = np.maximum(env, cyc)  # smoothing the running max keeps it above x but for rounding
    return np.append(env, env[0])


def _left_step(p: dict, fps: float) -> tuple[Motion, np.ndarray]:
    """A step with the LEFT foot swinging (stance: right foot at the origin)."""
    skel = humanoid_skeleton()
    style = _Style.of(p)
    frames = max(int(round(style.duration * fps)), 4)
    duration = frames / fps  # whole frames, so the heel strike K3 is the last frame exactly
    t = np.arange(frames + 1) / fps
    fp = _virtual_footprints(p, "left")
    stance, swing = fp[0], fp[-1]

    k2 = TOE_OFF + FLIGHT * _flight_pass_fraction(swing, fp[1], style)
    keytimes = np.array([0.0, TOE_OFF, k2, 1.0]) * duration
    tau = t / duration

    def solve(l_pitch_offset, r_pitch_offset):
        r_ankle, r_pitch, r_yaw, r_toe = _foot_track(tau, stance, fp[2], style, r_pitch_offset)
        l_ankle, l_pitch, l_yaw, l_toe = _foot_track(tau + 1.0, swing, fp[1], style, l_pitch_offset)

        # Pelvis: Catmull-Rom through mid-stance points over each footprint (pushed toward the midline,
        # sway toward the stance foot), one knot per step, footprint 0's mid-step; plus the pendulum bob.
        js = np.arange(-2, 3)
        pos = {j: fp[j][0] for j in range(-3, 4)}
        mids = []
        for j in js:
            mid = 0.5 * pos[j] + 0.25 * (pos[j - 1] + pos[j + 1])
            side = pos[j] - mid
            side[1] = 0.0
            n = np.linalg.norm(side)
            side = side / n if n > 1e-6 else np.array([1.0 if j % 2 else -1.0, 0.0, 0.0])
            point = mid + style.sway * side
            point[1] = pos[j][1] + ANKLE_HEIGHT + STANCE_REACH + HIP_DROP
            mids.append(point)
        mids = np.array(mids)
        s = 1.5 + tau  # knot index of footprint 0 is 2 in `mids`, reached at tau = MID_STANCE
        root = _catmull_rom(mids, s)
        phase = 2.0 * np.pi * (tau - MID_STANCE)
        root[:, 1] -= style.bob * 0.5 * (1.0 - np.cos(phase))

        # The pelvis heads halfway between the feet; the chest and the head turn on evenly from the stance
        # footprint's heading to the landing's, so they chain whatever the turns and a walk turning alike at every
        # step looks round at one rate. (Held halfway too, on a curve they turned in a burst after every join and
        # then stood still.)
        heading = 0.5 * np.radians(p["turn_deg"])
        looking = 2.0 * heading * tau
        cyc = np.pi * tau
        pelvis_yaw = heading + style.pelvis_yaw * np.cos(cyc)
        pelvis_rot = quat.mul(
            quat.from_yaw(pelvis_yaw), quat.mul(_rot_x(np.full_like(t, 0.3 * style.lean)), _rot_z(-style.pelvis_roll * np.sin(cyc)))
        )

        # Double support: dip the pelvis (periodically, centred on the heel strikes) as far as the landing
        # leg needs to arrive with the knee bent HEEL_STRIKE_KNEE; then, as a safety, lower it wherever a
        # leg would still have to straighten beyond MAX_REACH.
        def shortfall(root_y, reach_l, reach_r):
            out = []
            for side, ankle, reach in ((1.0, l_ankle, reach_l), (-1.0, r_ankle, reach_r)):
                hip = np.column_stack([root[:, 0], root_y, root[:, 2]])
                hip = hip + quat.mul_vec(pelvis_rot, np.array([side * HIP_WIDTH, -HIP_DROP, 0.0]))
                d = hip - ankle
                horiz = np.hypot(d[:, 0], d[:, 2])
                out.append(d[:, 1] - np.sqrt(np.maximum(reach**2 - horiz**2, 1e-6)))
            return out

        # In flight the swing foot's exact place does not matter: pull its target toward the hip where the
        # leg would straighten (knee >= FLIGHT_KNEE), fading out toward toe-off and heel strike, instead of
        # dragging the pelvis down.
        u = np.clip((tau + 1.0 - 1.0 - TOE_OFF) / FLIGHT, 0.0, 1.0)
        free = smoothstep(u / 0.35) * smoothstep((1.0 - u) / 0.3)  # in slowly: the knee must not jolt at toe-off
        hip = root + quat.mul_vec(pelvis_rot, np.array([HIP_WIDTH, -HIP_DROP, 0.0]))
        reach = np.linalg.norm(l_ankle - hip, axis=-1)
        limit = _reach(FLIGHT_KNEE)
        capped = reach - _soft_clearance(reach - limit, 0.03)
        scale = 1.0 + free * (capped / np.maximum(reach, 1e-9) - 1.0)
        l_ankle = hip + (l_ankle - hip) * scale[:, None]

        landing_short = max(float(shortfall(root[:, 1], _reach(HEEL_STRIKE_KNEE), MAX_REACH)[0][-1]), 0.0)
        root[:, 1] -= landing_short * (0.5 + 0.5 * np.cos(2.0 * np.pi * tau)) ** 2
        drops = shortfall(root[:, 1], _contact_reach(tau + 1.0), _contact_reach(tau))
        root[:, 1] -= _periodic_envelope(np.maximum(_soft_clearance(drops[0]), _soft_clearance(drops[1])))

        rotations = quat.identity((t.size, skel.joint_count))
        J = skel.index
        rotations[:, J("Hips")] = pelvis_rot

        # Spine counter-rotates and leans; the head stays level, looking the way the chest turns.
        thorax = quat.mul(quat.from_yaw(looking - 0.7 * style.pelvis_yaw * np.cos(cyc)), _rot_x(np.full_like(t, style.lean)))
        spine = quat.mul(quat.inv(pelvis_rot), thorax)
        for name in ("Spine", "Spine1", "Spine2"):
            rotations[:, J(name)] = quat.slerp(quat.identity(t.size), spine, np.full(t.size, 1.0 / 3.0))
        head = quat.mul(quat.from_yaw(looking), _rot_x(np.full_like(t, style.head_pitch)))
        neck = quat.mul(quat.inv(thorax), head)
        for name in ("Neck", "Head"):
            rotations[:, J(name)] = quat.slerp(quat.identity(t.size), neck, np.full(t.size, 0.5))

        # Arms swing opposite to the legs (left arm forward while the right leg is forward, at K0).
        arm_flex = style.arm_swing * np.cos(cyc)
        back = 0.7 * style.lean  # arms hang closer to vertical when the trunk leans
        for side, flex in ((1.0, arm_flex), (-1.0, -arm_flex)):
            arm = quat.mul(_rot_x(back - flex), _rot_z(np.full_like(t, -side * ARM_DOWN)))
            elbow_axis = quat.mul_vec(_rot_z(side * ARM_DOWN), np.array([1.0, 0.0, 0.0]))
            bend = style.elbow * (1.0 + flex / (3.0 * max(style.arm_swing, 1e-6)))  # a third more forward, less back
            prefix = "Left" if side > 0 else "Right"
            rotations[:, J(prefix + "Arm")] = arm
            rotations[:, J(prefix + "ForeArm")] = quat.from_axis_angle(np.broadcast_to(elbow_axis, (t.size, 3)), -bend)

        # Legs: two-bone IK to the ankle targets, knees toward the feet's headings; then feet and toes.
        local = np.broadcast_to(skel.offsets, (t.size, skel.joint_count, 3)).copy()
        local[:, 0] = root
        for prefix, ankle, pitch, yaw, toe in (
            ("Left", l_ankle, l_pitch, l_yaw, l_toe),
            ("Right", r_ankle, r_pitch, r_yaw, r_toe),
        ):
            hip_j, knee_j, foot_j, toe_j = (J(prefix + n) for n in ("UpLeg", "Leg", "Foot", "ToeBase"))
            prebend = _rot_x(np.full_like(t, 0.3))
            hip_pos = root + quat.mul_vec(pelvis_rot, skel.offsets[hip_j])
            knee_pos = hip_pos + quat.mul_vec(pelvis_rot, skel.offsets[knee_j])
            knee_rot = quat.mul(pelvis_rot, prebend)
            ankle_pos = knee_pos + quat.mul_vec(knee_rot, skel.offsets[foot_j])
            pole = np.stack([np.sin(yaw), np.zeros_like(yaw), np.cos(yaw)], axis=-1)
            hip_local, knee_local = two_bone_ik_local(
                pelvis_rot, pelvis_rot, knee_rot, hip_pos, knee_pos, ankle_pos, ankle, pole
            )
            rotations[:, hip_j] = hip_local
            rotations[:, knee_j] = knee_local
            knee_global = quat.mul(pelvis_rot, quat.mul(hip_local, knee_local))
            foot_global = quat.mul(quat.from_yaw(yaw), _rot_x(pitch))
            rotations[:, foot_j] = quat.mul(quat.inv(knee_global), foot_global)
            rotations[:, toe_j] = _rot_x(toe)
        return root, rotations

    # The swing foot's pitch is planned in the world; where that would bend the ankle beyond its range
    # (a level foot under a steeply flexed knee on stairs), the second pass pitches the foot with the shin.
    root, rotations = solve(None, None)
    lo, hi, w = np.radians(ANKLE_RANGE[0]), np.radians(ANKLE_RANGE[1]), np.radians(5.0)

    def ankle_offset(prefix, cycle):
        """Pitch change (a function of the foot's cycle phase) that keeps its ankle in range, from heel-off
        through the flight, gone before the heel strike; the same rule for both feet, so steps still chain."""
        q = rotations[:, skel.index(prefix + "Foot")]
        flex = np.angle(np.exp(2j * np.arctan2(q[:, 0], q[:, 3])))  # plantarflexion (+) / dorsiflexion (-)
        kept = flex + _soft_clearance(lo - flex, w)
        kept = kept - _soft_clearance(kept - hi, w)
        weight = smoothstep((cycle - HEEL_OFF) / 0.15) * (1.0 - smoothstep((cycle - 1.7) / 0.25))
        delta = (kept - flex) * weight
        return lambda x: np.interp(x, cycle, delta, left=0.0, right=0.0)

    root, rotations = solve(ankle_offset("Left", tau + 1.0), ankle_offset("Right", tau))
    rotations = quat.unroll(quat.normalize(rotations), axis=0)
    return Motion(skel, fps, root, rotations), keytimes


def generate_step(params: Mapping[str, float], foot: str, fps: float = 60.0) -> tuple[Motion, np.ndarray]:
    """One walking step in the stance frame (stance footprint at the origin, ground y = 0, facing +Z).

    `foot` is the swing foot, landing on the footprint given by `params` (forward_m, lateral_m, rise_m,
    turn_deg as in DESIGN, outward-positive; missing ones take TYPICAL_PARAMS). Returns the motion
    (frames at 0, 1/fps, ..., the last on the heel strike) and keytimes K0..K3 in seconds.
    """
    try:
        other_foot(foot)
    except ValueError as e:
        raise StepParameterError(str(e)) from None
    if not (np.isfinite(fps) and fps >= 10.0):
        raise StepParameterError(f"fps must be at least 10, got {fps!r}")
    p = _params(params)
    motion, keytimes = _left_step(p, float(fps))
    if foot == "right":
        from .library import mirror_motion

        motion = mirror_motion(motion)
    return motion, keytimes


# ---------------------------------------------------------------------------------------------- default library
DEFAULT_ID = "default"
DEFAULT_FPS = 60.0
# Grid levels per parameter (left-foot examples; the library mirrors them to the right foot). Chosen by
# measured held-out interpolation error, see bench/bench_default_library.py.
DEFAULT_GRID = {
    "forward_m": (0.3, 0.6, 0.9),
    "lateral_m": (0.05, 0.2, 0.35),
    "rise_m": (-0.3, 0.0, 0.3),
    "turn_deg": (-45.0, 0.0, 45.0),
}
PARAMETER_UNITS = {"forward_m": "m", "lateral_m": "m", "rise_m": "m", "turn_deg": "deg"}


def default_parameters(grid: Mapping[str, tuple] = DEFAULT_GRID):
    from .library import ParameterSpec

    return [
        ParameterSpec(n, PARAMETER_UNITS[n], float(min(grid[n])), float(max(grid[n])),
                      float(np.clip(TYPICAL_PARAMS[n], min(grid[n]), max(grid[n]))))
        for n in STEP_PARAMETERS
    ]


def default_examples(grid: Mapping[str, tuple] = DEFAULT_GRID, fps: float = DEFAULT_FPS, foot: str = "left"):
    """One generated example per grid point (full factorial), for `foot`."""
    from .library import Example

    levels = np.meshgrid(*[np.asarray(grid[n], dtype=float) for n in STEP_PARAMETERS], indexing="ij")
    points = np.stack([lv.ravel() for lv in levels], axis=-1)
    out = []
    for point in points:
        params = dict(zip(STEP_PARAMETERS, point))
        motion, keytimes = generate_step(params, foot, fps)
        name = "step_f{forward_m:.2f}_l{lateral_m:.2f}_r{rise_m:+.2f}_t{turn_deg:+.0f}".format(**params)
        out.append(Example(name, foot, point.copy(), keytimes, motion))
    return out


def _generator_fingerprint(grid: Mapping[str, tuple], fps: float) -> str:
    """Hash of the generator's source, the grid and the fps: cached examples are reused only when equal."""
    h = hashlib.sha256()
    for module in (__file__, humanoid_skeleton.__code__.co_filename):
        h.update(Path(module).read_bytes())
    h.update(repr(sorted((k, tuple(float(x) for x in v)) for k, v in grid.items())).encode())
    h.update(repr(float(fps)).encode())
    return h.hexdigest()[:32]


def cached_default_examples(cache_dir, grid: Mapping[str, tuple] = DEFAULT_GRID, fps: float = DEFAULT_FPS):
    """`default_examples`, read from `cache_dir` when generated there before by the same generator."""
    from .library import Example

    if cache_dir is None:
        return default_examples(grid, fps)
    path = Path(cache_dir) / f"default-examples-{_generator_fingerprint(grid, fps)}.npz"
    skel = humanoid_skeleton()
    try:
        with np.load(path) as data:
            # Each npz item access decompresses the whole array: read every array once.
            names, params, keytimes, frames, roots, rotations = (
                data[k] for k in ("names", "params", "keytimes", "frames", "roots", "rotations")
            )
        bounds = np.concatenate([[0], np.cumsum(frames)])
        return [
            Example(str(name), "left", p, keys, Motion(skel, fps, roots[a:b].copy(), rotations[a:b].copy()))
            for name, p, keys, a, b in zip(names, params, keytimes, bounds[:-1], bounds[1:])
        ]
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile):
        pass  # absent or unreadable: generate (and store) afresh
    examples = default_examples(grid, fps)
    try:
        save_npz(  # (concurrent builders never read a half-written file)
            path,
            names=np.array([e.name for e in examples]),
            params=np.stack([e.params for e in examples]),
            keytimes=np.stack([e.keytimes for e in examples]),
            frames=np.array([e.motion.frame_count for e in examples]),
            roots=np.concatenate([e.motion.root_positions for e in examples]),
            rotations=np.concatenate([e.motion.rotations for e in examples]),
        )
    except OSError:
        pass  # a read-only cache still works, it just does not speed up the next start
    return examples


def default_library(cache_dir=None, *, grid: Mapping[str, tuple] | None = None, fps: float = DEFAULT_FPS):
    """The built-in `default` library: generated steps on DEFAULT_GRID, mirrored, fitted and refined by
    engine.library. Generated on first use; the examples and the fit are cached in `cache_dir` (keyed by
    the generator's source and by content hash), so later builds skip both."""
    from .library import Library

    grid = DEFAULT_GRID if grid is None else grid
    return Library.build(
        DEFAULT_ID,
        "Procedural walking steps (built in)",
        humanoid_skeleton(),
        cached_default_examples(cache_dir, grid, fps),
        default_parameters(grid),
        HUMANOID_RIG,
        fps=fps,
        ankle_height=ANKLE_HEIGHT,
        flat_foot=HUMANOID_FLAT_FOOT,
        cache_dir=cache_dir,
    )


def root_relative_positions(root: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """Global joint positions minus the root position, (T, J, 3), of poses on the humanoid."""
    skel = humanoid_skeleton()
    local = np.broadcast_to(skel.offsets, rotations.shape[:-1] + (3,)).copy()
    local[..., 0, :] = 0.0
    return forward_kinematics(skel.parents, local, rotations)[1]


def interpolation_error(library, points: np.ndarray, foot: str = "left", samples: int = 61) -> np.ndarray:
    """RMS root-relative joint-position error (m) per parameter point (N, 4) of the library's blended
    step against the generator's true step, both sampled at the same generic times."""
    from .timewarp import generic_time_inverse

    names = [p.name for p in library.parameters]
    g = np.linspace(0.0, 3.0, samples)
    out = []
    for point in np.atleast_2d(points):
        params = dict(zip(names, point))
        truth, keys = generate_step(params, foot, library.fps)
        blend = library.blend(params, foot)
        true_root, true_rot, _ = truth.sample(generic_time_inverse(g, keys))
        b_root, b_rot = blend.sample(generic_time_inverse(g, blend.keytimes))
        d = root_relative_positions(b_root, b_rot) - root_relative_positions(true_root, true_rot)
        out.append(np.sqrt(np.mean(np.sum(d * d, axis=-1))))
    return np.array(out)


# ---------------------------------------------------------------------------------------------- checks
def foot_lowest_points(global_rotations: np.ndarray, global_positions: np.ndarray, prefix: str) -> np.ndarray:
    """Height (T,) of the lowest of heel, ball and toe tip of the humanoid's `prefix` ('Left'/'Right') foot."""
    skel = humanoid_skeleton()
    foot, toe = skel.index(prefix + "Foot"), skel.index(prefix + "ToeBase")
    heel = global_positions[:, foot] + quat.mul_vec(global_rotations[:, foot], HEEL_POINT)
    ball = global_positions[:, foot] + quat.mul_vec(global_rotations[:, foot], BALL_POINT)
    tip = global_positions[:, toe] + quat.mul_vec(global_rotations[:, toe], skel.end_sites[toe])
    return np.minimum(np.minimum(heel[:, 1], ball[:, 1]), tip[:, 1])


def knee_flexion_deg(global_positions: np.ndarray, hip: int, knee: int, ankle: int) -> np.ndarray:
    """Knee flexion (...,) in degrees from the joints' centres (..., J, 3): 0 with the leg straight."""
    thigh = global_positions[..., hip, :] - global_positions[..., knee, :]
    shin = global_positions[..., ankle, :] - global_positions[..., knee, :]
    cos = quat.dot(thigh, shin) / (np.linalg.norm(thigh, axis=-1) * np.linalg.norm(shin, axis=-1))
    return 180.0 - np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def knee_cycle(params: Mapping[str, float], fps: float = 120.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The left knee over one steady-state gait cycle from its heel strike (the right step, then the left):
    flexion in degrees from the joint positions, pelvis height and the cycle fraction, per frame (T,)."""
    knees, heights, phases = [], [], []
    for half, foot in enumerate(("right", "left")):
        motion, _ = generate_step(params, foot, fps)
        joints = (motion.skeleton.index(name) for name in ("LeftUpLeg", "LeftLeg", "LeftFoot"))
        knees.append(knee_flexion_deg(motion.global_positions(), *joints))
        heights.append(motion.root_positions[:, 1])
        phases.append(0.5 * (half + motion.times / motion.times[-1]))
    return np.concatenate(knees), np.concatenate(heights), np.concatenate(phases)


def step_checks(motion: Motion, keytimes: np.ndarray, foot: str, params: Mapping[str, float]) -> dict[str, float]:
    """Plausibility figures of one step on the humanoid (generated or blended), in metres and degrees.

    stance_drift_m: the standing foot's horizontal travel: of its heel rolling down from the heel strike (of its
    ankle after a forefoot landing) until the foot is flat (FOOT_FLAT of the step), then of its ankle until
    heel-off (HEEL_OFF);
    swing_clearance_m: highest lowest-point of the swing foot in flight above the higher of its two grounds
    (i-2 at -rise in steady state, i at +rise); penetration_m: deepest foot point below its ground (stance
    foot: 0; swing foot: its take-off ground before K1, the lower of both in flight, its landing ground at
    K3); knee_min_deg/knee_max_deg: signed knee flexion (negative = hyperextension); ankle_min_deg/
    ankle_max_deg: ankle flexion about its own axis (dorsiflexion negative); max_speed_deg_s and
    max_knee_speed_deg_s: joint angular speeds between frames.
    """
    p = _params(params)
    k = np.asarray(keytimes, dtype=float)
    grot, gpos = motion.global_transforms()
    t = motion.times
    swing = "Left" if foot == "left" else "Right"
    stance = "Right" if foot == "left" else "Left"
    skel = motion.skeleton
    rise = p["rise_m"]
    g_from, g_to = -rise, rise

    flat_at, heel_off = (k[0] + f * (k[-1] - k[0]) for f in (FOOT_FLAT, HEEL_OFF))
    ankle = gpos[:, skel.index(stance + "Foot")]
    heel = ankle + quat.mul_vec(grot[:, skel.index(stance + "Foot")], HEEL_POINT)
    # rolling down about the heel after a heel strike (over the footprint after a forefoot landing), then flat
    rolling, flat = t <= flat_at + 1e-9, (t >= flat_at - 1e-9) & (t <= heel_off + 1e-9)
    pivot = heel if heel[0, 1] <= foot_lowest_points(grot, gpos, stance)[0] + 1e-9 else ankle
    drift = max(np.linalg.norm((pivot[rolling] - pivot[0])[:, [0, 2]], axis=-1).max(),
                np.linalg.norm((ankle[flat] - ankle[flat][0])[:, [0, 2]], axis=-1).max())

    low_swing = foot_lowest_points(grot, gpos, swing)
    low_stance = foot_lowest_points(grot, gpos, stance)
    flight = (t > k[1] + 1e-9) & (t < k[-1] - 1e-9)
    ground = np.where(t <= k[1] + 1e-9, g_from, np.where(flight, min(g_from, g_to), g_to))
    penetration = max(float(np.max(ground - low_swing)), float(np.max(-low_stance)), 0.0)
    clearance = float(low_swing[flight].max() - max(g_from, g_to)) if flight.any() else 0.0

    knees = [quat.to_scaled_axis(motion.rotations[:, skel.index(s + "Leg")])[:, 0] for s in ("Left", "Right")]
    knees = np.degrees(np.stack(knees))
    ankles = []
    for s in ("Left", "Right"):
        q = motion.rotations[:, skel.index(s + "Foot")]
        ankles.append(np.angle(np.exp(2j * np.arctan2(q[:, 0], q[:, 3]))))  # about the ankle's own X
    ankles = np.degrees(np.stack(ankles))
    rel = quat.mul(quat.inv(motion.rotations[:-1]), motion.rotations[1:])
    speed = np.degrees(quat.angle(rel)) * motion.fps
    knee_cols = [skel.index("LeftLeg"), skel.index("RightLeg")]
    return {
        "stance_drift_m": float(drift),
        "swing_clearance_m": clearance,
        "penetration_m": penetration,
        "knee_min_deg": float(knees.min()),
        "knee_max_deg": float(knees.max()),
        "ankle_min_deg": float(ankles.min()),
        "ankle_max_deg": float(ankles.max()),
        "max_speed_deg_s": float(speed.max()),
        "max_knee_speed_deg_s": float(speed[:, knee_cols].max()),
    }
