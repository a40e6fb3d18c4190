"""Walk quality on every example course, with and without foot locking, and engine speed; prints tables.

    .venv/bin/python bench/walk_metrics.py [--library default|true] [--fps 60] [--repeat 31] [COURSE ...]

`--library true` uses the procedural generator's true step for every parameter set (no interpolation
error) behind the same interface, to separate interpolation error from joining/locking error.
The speed table (bench/bench_walk.py) times a 20-step straight-and-turning walk at 60 fps (engine time only,
library warm).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))


def true_steps():
    """The generator's exact step for any parameters, behind the library interface (shared with the tests)."""
    sys.path.insert(0, str(ROOT / "tests"))
    from walk_support import ProceduralSteps

    return ProceduralSteps()


def load_library(name: str, cache_dir):
    """'default' (the built-in library, cached in `cache_dir`) or 'true' (the generator's exact steps)."""
    if name == "true":
        return true_steps()
    from engine.procedural import default_library

    Path(cache_dir).mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    library = default_library(cache_dir)
    print(f"library 'default' ready in {time.perf_counter() - t:.2f} s")
    return library


def frame_rates_and_library(doc: str, fps=(60.0, 240.0)):
    """A bench's command line (its docstring's first line; --fps, several; --cache-dir) and the default library."""
    import argparse

    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--fps", type=float, nargs="+", default=list(fps))
    parser.add_argument("--cache-dir", default=str(Path(__file__).resolve().parents[1] / "var" / "cache"))
    args = parser.parse_args()
    return args.fps, load_library("default", args.cache_dir)


def twenty_steps() -> list[dict]:
    out, centre, heading = [], np.zeros(2), 0.0
    for i in range(21):
        foot = "left" if i % 2 == 0 else "right"
        side = 1.0 if foot == "left" else -1.0
        left = np.array([np.cos(heading), -np.sin(heading)])
        x, z = centre + side * 0.1 * left
        out.append({"foot": foot, "position": [float(x), 0.0, float(z)], "yaw_deg": float(np.degrees(heading))})
        heading += np.radians(10.0 * np.sin(0.5 * i))
        centre = centre + 0.65 * np.array([np.sin(heading), np.cos(heading)])
    return out


def mm(v):
    return "   -" if v is None else f"{1000 * v:6.2f}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("courses", nargs="*", help="course names in examples/ (default: all)")
    parser.add_argument("--library", default="default", choices=["default", "true"])
    parser.add_argument("--fps", type=float, default=None)
    parser.add_argument("--repeat", type=int, default=31, help="timing runs per row (median)")
    parser.add_argument("--cache-dir", default=str(ROOT / "var" / "cache"))
    args = parser.parse_args()

    from engine.feet import library_legs
    from engine.walk import synthesize_walk

    sys.path.insert(0, str(ROOT / "tests"))
    from walk_support import rolloff_slides

    library = load_library(args.library, args.cache_dir)
    legs = library_legs(library)
    names = args.courses or sorted(p.stem for p in (ROOT / "examples").glob("*.json"))

    print(f"\nquality per course ({args.library} library): millimetres, joins as x the fastest inside a step, "
          f"the fastest joint turn of the walk in degrees/s, how far a rolling-off foot's ball and toe tip slide on the ground")
    print(f"{'course':<9} {'lock':<4} {'steps':>5} {'frames':>6} {'h max':>6} {'h mean':>6} {'v max':>6} "
          f"{'v mean':>6} {'skate':>6} {'yaw°':>5} {'join':>5} {'fastest':>7} {'swing pen':>9} {'stand pen':>9} {'clamped':>7} {'unreach':>7} {'ball':>6} {'tip':>6}")
    for name in names:
        course = json.loads((ROOT / "examples" / f"{name}.json").read_text())
        for locking in (True, False):
            w = synthesize_walk(library, course["footsteps"], fps=args.fps or course.get("fps", 60),
                                foot_locking=locking, terrain=course.get("terrain"))
            m = w.metrics
            balls, tips = rolloff_slides(w, legs)
            print(f"{name:<9} {'on' if locking else 'off':<4} {len(w.steps):>5} {m['frame_count']:>6} "
                  f"{mm(m['footprint_horizontal_max_m'])} {mm(m['footprint_horizontal_mean_m'])} "
                  f"{mm(m['footprint_vertical_max_m'])} {mm(m['footprint_vertical_mean_m'])} {mm(m['foot_skate_max_m'])} "
                  f"{m['footprint_yaw_max_deg']:5.2f} {m['join_to_inside_ratio']:5.2f} "
                  f"{max(m['join_angular_speed_max_deg_s'], m['inside_angular_speed_max_deg_s']):7.0f} {mm(m.get('swing_terrain_penetration_max_m')):>9} "
                  f"{mm(m.get('terrain_penetration_max_m')):>9} {sum(s['clamped'] for s in w.steps):>7} "
                  f"{len({(u['step'], u['foot']) for u in m['unreachable']}):>7} {mm(max(balls))} {mm(max(tips))}")

    print()
    from bench_walk import speed_table

    speed_table(library, args.library, args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
