"""Walk quality on every example course, with and without foot locking, and engine speed; prints tables.

    .venv/bin/python bench/walk_metrics.py [--library default|true] [--fps 60] [--repeat 5] [COURSE ...]

`--library true` uses the procedural generator's true step for every parameter set (no interpolation
error) behind the same interface, to separate interpolation error from joining/locking error.
The speed table times a 20-step straight-and-turning walk at 60 fps (engine time only, library warm).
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


def true_steps():
    """The generator's exact step for any parameters, behind the library interface (shared with the tests)."""
    sys.path.insert(0, str(ROOT / "tests"))
    from walk_support import ProceduralSteps

    return ProceduralSteps()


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
    parser.add_argument("--repeat", type=int, default=5, help="timing runs (median)")
    parser.add_argument("--cache-dir", default=str(ROOT / "var" / "cache"))
    args = parser.parse_args()

    from engine.walk import synthesize_walk

    if args.library == "true":
        library = true_steps()
    else:
        from engine.procedural import default_library

        Path(args.cache_dir).mkdir(parents=True, exist_ok=True)
        t = time.perf_counter()
        library = default_library(args.cache_dir)
        print(f"library 'default' ready in {time.perf_counter() - t:.2f} s")
    names = args.courses or sorted(p.stem for p in (ROOT / "examples").glob("*.json"))

    print(f"\nquality per course ({args.library} library): millimetres, joins as x the fastest inside a step")
    print(f"{'course':<9} {'lock':<4} {'steps':>5} {'frames':>6} {'h max':>6} {'h mean':>6} {'v max':>6} "
          f"{'v mean':>6} {'skate':>6} {'yaw°':>5} {'join':>5} {'swing pen':>9} {'stand pen':>9} {'clamped':>7} {'unreach':>7}")
    for name in names:
        course = json.loads((ROOT / "examples" / f"{name}.json").read_text())
        for locking in (True, False):
            w = synthesize_walk(library, course["footsteps"], fps=args.fps or course.get("fps", 60),
                                foot_locking=locking, terrain=course.get("terrain"))
            m = w.metrics
            print(f"{name:<9} {'on' if locking else 'off':<4} {len(w.steps):>5} {m['frame_count']:>6} "
                  f"{mm(m['footprint_horizontal_max_m'])} {mm(m['footprint_horizontal_mean_m'])} "
                  f"{mm(m['footprint_vertical_max_m'])} {mm(m['footprint_vertical_mean_m'])} {mm(m['foot_skate_max_m'])} "
                  f"{m['footprint_yaw_max_deg']:5.2f} {m['join_to_inside_ratio']:5.2f} {mm(m.get('swing_terrain_penetration_max_m')):>9} "
                  f"{mm(m.get('terrain_penetration_max_m')):>9} {sum(s['clamped'] for s in w.steps):>7} "
                  f"{len({(u['step'], u['foot']) for u in m['unreachable']}):>7}")

    steps = twenty_steps()
    timed = TimedLibrary(library)
    print(f"\nengine time, 20-step walk at 60 fps ({args.library} library, median of {args.repeat}); "
          "'blend' = inside library.blend and StepBlend.sample, 'walk' = the rest")
    print(f"{'foot locking':<12} {'frames':>6} {'total ms':>9} {'frames/s':>9} {'blend ms':>9} {'walk ms':>8} {'walk frames/s':>13}")
    for locking in (False, True):
        runs = []
        for _ in range(args.repeat + 1):
            timed.seconds = 0.0
            t = time.perf_counter()
            w = synthesize_walk(timed, steps, fps=60, foot_locking=locking)
            runs.append((time.perf_counter() - t, timed.seconds))
        total, blend = np.median(np.array(runs[1:]), axis=0)
        f = w.motion.frame_count
        print(f"{'on' if locking else 'off':<12} {f:>6} {1000 * total:9.2f} {f / total:9.0f} {1000 * blend:9.2f} "
              f"{1000 * (total - blend):8.2f} {f / max(total - blend, 1e-9):13.0f}")
    return 0


class TimedLibrary:
    """A library wrapper that adds up the time spent blending and sampling steps."""

    def __init__(self, library):
        self._library = library
        self.seconds = 0.0

    def __getattr__(self, name):
        return getattr(self._library, name)

    def blend(self, params, foot, **kw):
        t = time.perf_counter()
        blend = self._library.blend(params, foot, **kw)
        self.seconds += time.perf_counter() - t
        return TimedBlend(blend, self)


class TimedBlend:
    def __init__(self, blend, owner):
        self._blend, self._owner = blend, owner
        self.keytimes = blend.keytimes

    def sample(self, times):
        t = time.perf_counter()
        out = self._blend.sample(times)
        self._owner.seconds += time.perf_counter() - t
        return out


if __name__ == "__main__":
    sys.exit(main())
