"""Gait of the procedural step generator against human walking: knee and pelvis figures per step length; prints a table.

    .venv/bin/python bench/gait_profile.py [--fps 120]

One gait cycle of the left leg from its heel strike (the right step, then the left step, steady state): knee
flexion at heel strike, at the other foot's heel strike and at toe-off, the swing peak, the largest knee
extension on the way from terminal stance to that peak (a knee that reverses), how much its speed jumps at heel
strike (from the swing's last frame to the stance's first: the knee kinks), pelvis excursion, and the fastest knee
turn of the step. Measured human walking: knee ~5° at heel strike, 15-20° in loading, 35-40° at
toe-off, 60-65° in swing; pelvis 4-5 cm at comfortable steps. Then, over every step of the default library's grid
(both feet, 60 fps, as the library is built), the fastest joint turn and the least swing clearance. Last, where
../shared/data/cmu is present, the same knee figures of real capture (CMU 35_01, 0.71-0.73 m steps, low-passed as
on import), measured the same way from the joints' centres: the peer a joint-centre skeleton is to be judged by."""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from engine.procedural import DEFAULT_GRID, TOE_OFF, generate_step, knee_cycle, knee_flexion_deg, step_checks  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fps", type=float, default=120.0)
    args = parser.parse_args()
    print(f"left knee over one gait cycle of level straight steps at {args.fps:g} fps; degrees, cm, degrees/s")
    print(f"{'forward_m':>9} {'heel strike':>11} {'other strikes':>13} {'toe-off':>7} {'peak':>5} {'reversal':>8} "
          f"{'HS jump':>7} {'pelvis cm':>9} {'knee speed':>10}")
    for forward in (0.3, 0.5, 0.6, 0.7, 0.8, 0.9):
        params = {"forward_m": forward}
        knee, height, phase = knee_cycle(params, args.fps)
        at = lambda x: float(knee[np.argmin(np.abs(phase - x))])  # noqa: E731
        rising = knee[(phase >= 0.35) & (phase <= phase[np.argmax(knee)])]
        reversal = extension(rising)
        jump = ((knee[1] - knee[0]) - (knee[-1] - knee[-2])) * args.fps  # the cycle starts and ends at heel strike
        motion, keys = generate_step(params, "left", 60.0)
        speed = step_checks(motion, keys, "left", params)["max_knee_speed_deg_s"]
        print(f"{forward:9.2f} {knee[0]:11.1f} {at(0.5):13.1f} {at(0.5 + 0.5 * TOE_OFF):7.1f} {knee.max():5.1f} "
              f"{reversal:8.1f} {jump:7.0f} {100 * np.ptp(height):9.1f} {speed:10.0f}")
    names = list(DEFAULT_GRID)
    checks = [step_checks(*generate_step(dict(zip(names, values)), foot, 60.0), foot, dict(zip(names, values)))
              for values in itertools.product(*DEFAULT_GRID.values()) for foot in ("left", "right")]
    print(f"\nthe default library's {len(checks)} grid steps at 60 fps: the fastest joint turn "
          f"{max(c['max_speed_deg_s'] for c in checks):.0f}°/s (knee {max(c['max_knee_speed_deg_s'] for c in checks):.0f}°/s); "
          f"the swing sole at least {100 * min(c['swing_clearance_m'] for c in checks):.1f} cm over the ground at its peak")
    capture_knees()
    return 0


def extension(rising: np.ndarray) -> float:
    """The most a knee on its way to a peak extends (degrees) before it bends on."""
    return float(np.max(np.maximum.accumulate(rising) - rising))


def capture_knees() -> None:
    """Knee flexion of CMU 35_01 at each heel strike, at the other foot's heel strikes, at toe-off, and its swing
    peaks and reversals, from its contacts as the importer detects them."""
    from engine.contacts import detect_foot_contacts
    from engine.gait import FEET
    from engine.importer import prepare_clips
    from engine.segment import foot_points

    path = Path(__file__).resolve().parents[2] / "shared" / "data" / "cmu" / "35_01.bvh"
    if not path.is_file():
        print("\n(CMU 35_01 absent: no capture to compare with)")
        return
    prepared = prepare_clips([(path.name, path.read_text())])
    (_, motion, _), rig = prepared.clips[0], prepared.rig
    points = foot_points(motion, rig)
    contacts = {f: detect_foot_contacts(*points[f], motion.fps, f) for f in FEET}
    g = motion.global_positions()
    rows = {"heel strike": [], "other strikes": [], "toe-off": [], "peak": [], "reversal": []}
    for foot, other in (("left", "right"), ("right", "left")):
        flexion = knee_flexion_deg(g, *(motion.skeleton.index(rig[f"{foot}_{r}"]) for r in ("hip", "knee", "ankle")))
        own, theirs = contacts[foot], contacts[other]
        rows["heel strike"] += flexion[own.strikes].tolist()
        rows["other strikes"] += flexion[theirs.strikes].tolist()
        rows["toe-off"] += flexion[own.toe_offs].tolist()
        for start in theirs.strikes:  # from the other heel strike to this leg's swing peak (before its next strike)
            ahead = own.strikes[own.strikes > start]
            if len(ahead):
                swing = flexion[start:ahead[0]]
                rising = swing[:np.argmax(swing) + 1]
                rows["peak"].append(float(swing.max()))
                rows["reversal"].append(extension(rising))
    print(f"\nCMU 35_01 as imported ({motion.fps:g} fps, both knees), degrees: "
          + ", ".join(f"{name} {min(v):.0f}-{max(v):.0f}" for name, v in rows.items() if v))


if __name__ == "__main__":
    sys.exit(main())
