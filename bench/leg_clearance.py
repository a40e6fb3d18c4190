"""How far the swing leg passes from the standing one: the soles (heel to toe tip) and the shins (ankle to knee),
as lines, while the swing foot is 2 cm or more in the air (and 4 cm); walking in one line, crossing over, turning back.

    .venv/bin/python bench/leg_clearance.py [--fps 60 240]

The courses (tests/walk_support: crossing_over, turning_back) walked with foot locking. Sole lines about 10 cm
apart leave a centimetre or so between feet, shin lines about 9 cm between shins. Where a walk's footprints lie
closer than that (turning back on the spot), its feet meet them there: only the middle of the swing can go round.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "tests"))


def main() -> int:
    from engine.feet import library_legs
    from engine.walk import synthesize_walk
    from walk_metrics import frame_rates_and_library
    from walk_support import crossing_over, swing_gaps, turning_back

    frame_rates, library = frame_rates_and_library(__doc__)
    legs = library_legs(library)
    courses = {"in one line": crossing_over(0.0), "crossing over 3 cm": crossing_over(0.03),
               "crossing over 6 cm": crossing_over(0.06), "turning back in 2": turning_back(2),
               "turning back in 3": turning_back(3), "turning back in 4": turning_back(4)}
    print(f"{'course':<20} {'fps':>4} {'soles cm':>8} {'shins cm':>8} {'4 cm up: soles':>14} {'shins':>5} {'fastest °/s':>11}")
    for name, steps in courses.items():
        for fps in frame_rates:
            walk = synthesize_walk(library, steps, fps=fps)
            (soles, shins), (high_soles, high_shins) = swing_gaps(walk, legs, 0.02), swing_gaps(walk, legs, 0.04)
            print(f"{name:<20} {fps:4.0f} {100 * soles:8.1f} {100 * shins:8.1f} {100 * high_soles:14.1f} {100 * high_shins:5.1f} "
                  f"{walk.motion.turn_speeds().max():11.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
