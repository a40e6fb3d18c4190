"""Walks whose step lengths the default library does not reach (every step clamped to its 0.3 m forward minimum):
strafing, stepping in place, walking backwards, turning on the spot; one stride longer than its longest among
steps it takes; and footprints narrower or wider apart than its steps go; prints four tables.

    .venv/bin/python bench/clamped_walks.py

With foot locking: how far the body goes forward and back (its range along the walk's heading and the range of its
speed there), how far a swing ankle strays ahead of or behind the footprints it leaves and lands on, the fastest
joint turn, the footprint error and the skate; the body's figures from the first frame on, the ankle's from the
second step on (the first step's trailing foot comes from no footprint).

Turning on the spot, 45 degrees a footstep (every step at the corner of the library's domain: 0.3 m, the turn
clamped to 45 degrees inward), at 60 and 240 fps: the fastest joint turn of the free blend and with locking.

One long stride (1.1 to 1.3 m, clamped to the library's 0.9 m) among 0.65 m steps, at 60 and 144 fps, with locking:
how far the body comes down within 0.15 s of the long stride's heel strike (it is low already there, as in a
lunge), the body's fastest vertical and horizontal speed over the walk, and the fastest joint turn.

Straight 0.65 m steps whose footprints lie in one line, cross it, or lie up to 0.6 m apart (the library's steps
are 5-35 cm wide), with locking: how far the pelvis sways from side to side (from the third step to the one before
the last), how far a swing ankle strays across from its foot's footprints, how close the swing and standing shins
come (as lines, while the swing foot is 4 cm or more in the air), and the fastest joint turn."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))


def courses() -> dict[str, list[dict]]:
    def foot(i):
        return "left" if i % 2 == 0 else "right"

    strafe = [{"foot": foot(i), "position": [0.3 * (i // 2) + (0.1 if i % 2 == 0 else -0.05), 0.0, 0.0], "yaw_deg": 0.0}
              for i in range(12)]
    in_place = [{"foot": foot(i), "position": [0.1 if i % 2 == 0 else -0.1, 0.0, 0.0], "yaw_deg": 0.0} for i in range(8)]
    backwards = [{"foot": foot(i), "position": [0.1 if i % 2 == 0 else -0.1, 0.0, -0.3 * i], "yaw_deg": 0.0}
                 for i in range(8)]
    return {"strafing 0.3 m": strafe, "in place": in_place, "backwards 0.3 m": backwards}


def main() -> int:
    from engine.walk import synthesize_walk
    from walk_metrics import load_library

    sys.path.insert(0, str(ROOT / "tests"))
    from engine.feet import library_legs
    from walk_support import crossing_over, pelvis_sway, swing_gaps, turning_on_the_spot

    library = load_library("default", ROOT / "var" / "cache")
    print(f"{'course':<16} {'clamped':>7} {'body cm':>7} {'body m/s':>13} {'ankle off cm':>12} {'fastest':>7} "
          f"{'h max mm':>8} {'skate mm':>8}")
    for name, steps in courses().items():
        walk = synthesize_walk(library, steps)
        motion = walk.motion
        z = motion.root_positions[:, 2]  # every course heads along +Z
        speed = np.diff(z) * motion.fps
        g = motion.global_positions()
        off = 0.0
        for s in walk.steps[1:]:
            ankle = g[s["start_frame"]:s["end_frame"] + 1, motion.skeleton.index(library.rig[f"{s['foot']}_ankle"])]
            ends = [steps[s["footstep"] - 2]["position"][2], steps[s["footstep"]]["position"][2]]
            off = max(off, ankle[:, 2].max() - max(ends), min(ends) - ankle[:, 2].min())
        m = walk.metrics
        print(f"{name:<16} {sum(s['clamped'] for s in walk.steps):>3}/{len(walk.steps):<3} {100 * np.ptp(z):7.1f} "
              f"{speed.min():6.2f}..{speed.max():5.2f} {100 * off:12.1f} {motion.turn_speeds().max():7.0f} "
              f"{1000 * m['footprint_horizontal_max_m']:8.2f} {1000 * m['foot_skate_max_m']:8.2f}")
    print(f"\n{'turning on the spot, 45°':<26} {'fps':>4} {'free °/s':>8} {'locked °/s':>10} {'h max mm':>8} {'skate mm':>8}")
    for fps in (60.0, 240.0):
        free = synthesize_walk(library, turning_on_the_spot(), fps=fps, foot_locking=False)
        walk = synthesize_walk(library, turning_on_the_spot(), fps=fps)
        m = walk.metrics
        print(f"{'':<26} {fps:4.0f} {free.motion.turn_speeds().max():8.0f} {walk.motion.turn_speeds().max():10.0f} "
              f"{1000 * m['footprint_horizontal_max_m']:8.2f} {1000 * m['foot_skate_max_m']:8.2f}")
    print(f"\n{'one long stride':<16} {'fps':>4} {'landed m':>8} {'then down cm':>12} {'up/down m/s':>11} "
          f"{'ahead m/s':>9} {'fastest':>7} {'h max mm':>8} {'skate mm':>8}")
    for stride in (1.1, 1.2, 1.3):
        for fps in (60.0, 144.0):
            walk = synthesize_walk(library, long_stride(stride), fps=fps)
            root, m = walk.motion.root_positions, walk.metrics
            landed = next(s for s in walk.steps if s["footstep"] == 5)["end_frame"]
            height = root[landed, 1]
            down = height - root[landed:landed + int(0.15 * fps), 1].min()
            up_down = np.abs(np.diff(root[:, 1])).max() * fps
            ahead = np.linalg.norm(np.diff(root[:, [0, 2]], axis=0), axis=1).max() * fps
            print(f"{f'{stride} m':<16} {fps:4.0f} {height:8.3f} {100 * down:12.1f} {up_down:11.2f} {ahead:9.2f} "
                  f"{walk.motion.turn_speeds().max():7.0f} {1000 * m['footprint_horizontal_max_m']:8.2f} "
                  f"{1000 * m['foot_skate_max_m']:8.2f}")
    print(f"\n{'footprints':<22} {'sway cm':>7} {'ankle across cm':>15} {'shins cm':>8} {'fastest':>7} {'h max mm':>8} "
          f"{'skate mm':>8}")
    legs = library_legs(library)
    for by in (0.0, 0.03, 0.06, 0.1, -0.15, -0.25, -0.3):  # each footprint `by` past the line (less: apart)
        steps = crossing_over(by)
        walk = synthesize_walk(library, steps)
        sway = pelvis_sway(walk)
        g = walk.motion.global_positions()[walk.steps[2]["start_frame"]:walk.steps[-2]["end_frame"]]
        across = max(np.abs(g[:, walk.motion.skeleton.index(library.rig[f"{f}_ankle"]), 0] - x).max()
                     for f, x in (("left", steps[0]["position"][0]), ("right", steps[1]["position"][0])))
        m = walk.metrics
        label = "in one line" if by == 0 else (f"crossing it by {100 * by:.0f} cm" if by > 0 else f"{-200 * by:.0f} cm apart")
        print(f"{label:<22} {100 * sway:7.1f} {100 * across:15.1f} {100 * swing_gaps(walk, legs)[1]:8.1f} "
              f"{walk.motion.turn_speeds().max():7.0f} {1000 * m['footprint_horizontal_max_m']:8.2f} "
              f"{1000 * m['foot_skate_max_m']:8.2f}")
    return 0


def long_stride(stride: float) -> list[dict]:
    """Straight 0.65 m steps, and footprint 5 `stride` past footprint 4."""
    zs = np.cumsum([0.0] + [0.65] * 4 + [stride] + [0.65] * 4)
    return [{"foot": "left" if i % 2 == 0 else "right", "position": [0.1 if i % 2 == 0 else -0.1, 0.0, float(z)],
             "yaw_deg": 0.0} for i, z in enumerate(zs)]


if __name__ == "__main__":
    raise SystemExit(main())
