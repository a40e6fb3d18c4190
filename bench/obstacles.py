"""Stepping over a wall or kerb between two level footprints: the fastest joint turn and the swing feet's depth in
the terrain, over the wall's height and how close it stands to the footprint the foot leaves or lands on.

    .venv/bin/python bench/obstacles.py [--fps 60 240]

Each course (tests/walk_support.wall_course) is eight level footprints 0.7 m apart with a 12 cm thick wall across
the way between footprints 3 and 4, `gap` ahead of the toes of the foot that leaves (take-off) or behind the heel
of the foot that lands (landing); walked with foot locking. A walking knee stays under about 400°/s, and
~1,000°/s is a pop, not a motion. The swing depth is the walk's own metric.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "tests"))

HEIGHTS = (0.10, 0.15, 0.20, 0.25, 0.30, 0.35)
GAPS = (0.05, 0.15, 0.30)


def main() -> int:
    from engine.walk import synthesize_walk
    from walk_metrics import frame_rates_and_library
    from walk_support import wall_course

    frame_rates, library = frame_rates_and_library(__doc__)
    print("fastest joint turn (°/s) per wall height and gap, with locking; worst swing depth and footprint error after")
    for fps in frame_rates:
        for side in ("take-off", "landing"):
            print(f"\n{side} side, {fps:g} fps: gap (m) " + " ".join(f"{g:>6.2f}" for g in GAPS))
            depth = error = 0.0
            fastest = []
            for height in HEIGHTS:
                row = []
                for gap in GAPS:
                    steps, terrain = wall_course(height, gap, side)
                    walk = synthesize_walk(library, steps, fps=fps, terrain=terrain)
                    m = walk.metrics
                    row.append(float(walk.motion.turn_speeds().max()))
                    depth = max(depth, m["swing_terrain_penetration_max_m"])
                    error = max(error, m["footprint_horizontal_max_m"], m["footprint_vertical_max_m"])
                fastest.append(row)
                print(f"  wall {height:.2f} m tall        " + " ".join(f"{v:6.0f}" for v in row))
            fastest = np.array(fastest)
            kerbs = fastest[np.array(HEIGHTS) <= 0.2]
            print(f"  up to 0.20 m: median {np.median(kerbs):.0f}°/s, at most {kerbs.max():.0f}; all: median "
                  f"{np.median(fastest):.0f}, at most {fastest.max():.0f}; swing soles at most {depth * 1000:.1f} mm into "
                  f"the terrain, footprints within {error * 1000:.2f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
