"""Stairs whose treads only just hold the foot: footprints at the treads' centres, so a standing toe tip reaches
into the next riser; the fastest joint turn and the swing feet's depth in the stairs, over treads x risers. Then
stairs down whose footprints lie just past the nosing stepped down from, so the back of the heel passes it close.

    .venv/bin/python bench/tight_stairs.py [--fps 60] [--count 4]

Each course (tests/walk_support.stairs_course) is level ground, `--count` stairs up (or down), then level again,
walked with foot locking. The fastest turn is the walk's fastest joint (and which): a walking knee stays under
about 400°/s, and ~1,000°/s is a pop, not a motion. The swing depth is the walk's own metric (the sole from the
back of the heel to the ball, 1.5 cm apart, and the toe tip).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "tests"))

TREADS = (0.20, 0.24, 0.28, 0.32, 0.36, 0.40)
RISERS = (0.15, 0.17, 0.20, 0.22)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fps", type=float, default=60.0)
    parser.add_argument("--count", type=int, default=4, help="stairs in each course")
    parser.add_argument("--cache-dir", default=str(ROOT / "var" / "cache"))
    args = parser.parse_args()

    from engine.walk import synthesize_walk
    from walk_metrics import load_library
    from walk_support import stairs_course

    library = load_library("default", args.cache_dir)
    names = library.skeleton.names
    print(f"\ntight stairs at {args.fps:g} fps, {args.count} stairs each, with locking")
    print(f"{'tread m':>7} {'riser m':>7} {'way':>4} {'fastest °/s':>11} {'joint':>14} {'swing depth mm':>14} {'clamped':>7}")
    fastest = {}
    for tread in TREADS:
        for riser in RISERS:
            for down in (False, True):
                steps, terrain = stairs_course(tread, riser, args.count, down)
                walk = synthesize_walk(library, steps, fps=args.fps, terrain=terrain)
                speed = walk.motion.turn_speeds()
                joint = names[int(np.unravel_index(np.argmax(speed), speed.shape)[1])]
                way = "down" if down else "up"
                fastest[tread, riser, way] = float(speed.max())
                print(f"{tread:7.2f} {riser:7.2f} {way:>4} {speed.max():11.0f} {joint:>14} "
                      f"{1000 * walk.metrics['swing_terrain_penetration_max_m']:14.2f} "
                      f"{sum(s['clamped'] for s in walk.steps):7d}")
    for way in ("up", "down"):
        values = [v for (t, r, w), v in fastest.items() if w == way]
        print(f"{way:>4}: fastest turn median {np.median(values):.0f}°/s, worst {max(values):.0f}°/s; "
              f"{sum(v >= 900.0 for v in values)} of {len(values)} at 900°/s or more")

    tread = 0.32
    print(f"\nstairs down, {tread} m treads, each footprint this far past the nosing it steps down from, with locking")
    print(f"{'riser m':>7} {'past m':>6} {'fps':>4} {'fastest °/s':>11} {'joint':>14} {'swing depth mm':>14}")
    depths, turns = [], []
    for riser in (0.17, 0.20):
        for behind in (0.07, 0.12, 0.16):
            steps, terrain = stairs_course(tread, riser, args.count, down=True, on=tread - behind)
            for fps in (30.0, 60.0, 120.0):
                walk = synthesize_walk(library, steps, fps=fps, terrain=terrain)
                speed = walk.motion.turn_speeds()
                joint = names[int(np.unravel_index(np.argmax(speed), speed.shape)[1])]
                depths.append(walk.metrics["swing_terrain_penetration_max_m"])
                turns.append(float(speed.max()))
                print(f"{riser:7.2f} {behind:6.2f} {fps:4.0f} {speed.max():11.0f} {joint:>14} {1000 * depths[-1]:14.2f}")
    print(f"down past the nosing: swing depth at most {1000 * max(depths):.2f} mm; fastest turn {min(turns):.0f}-{max(turns):.0f}°/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
