"""Engine speed of walk synthesis: a 20-step walk at 60 fps with and without foot locking; prints a table.

    .venv/bin/python bench/bench_walk.py [--repeat 31] [--blend-ms 0.2] [--library default|true]

Engine time only (library loaded and warm, no service). Each run is split into the library's blend
(`library.blend_steps` + `StepBlends.sample`) and the walk code (everything else: validation, placement, joining,
timing, FK, foot locking, terrain checks, metrics). A second measurement runs the walk code alone with
every blend sample memoised, which isolates it from the blend's noise. Medians of `--repeat` runs; the
machine may be busy, so the ratios to the target are the figures to read. Target: 100,000 output frames
per second of engine time; `--blend-ms` is the blend cost per step assumed for the projected total.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

TARGET_FPS = 100_000


class TimedLibrary:
    """A library wrapper that adds up the time (wall and CPU) spent blending and sampling steps."""

    def __init__(self, library):
        self._library = library
        self.wall = self.cpu = 0.0

    def __getattr__(self, name):
        return getattr(self._library, name)

    def blend_steps(self, params, foot):
        t, c = time.perf_counter(), time.process_time()
        blends = self._library.blend_steps(params, foot)
        self.wall += time.perf_counter() - t
        self.cpu += time.process_time() - c
        return TimedBlends(blends, self)


class TimedBlends:
    def __init__(self, blends, owner):
        self._blends, self._owner = blends, owner
        self.keytimes = blends.keytimes

    def sample(self, step, times):
        t, c = time.perf_counter(), time.process_time()
        out = self._blends.sample(step, times)
        self._owner.wall += time.perf_counter() - t
        self._owner.cpu += time.process_time() - c
        return out


class MemoLibrary:
    """Blends and their samples computed once and replayed (copies): times the walk code alone."""

    def __init__(self, library):
        self._library = library
        self._blends = {}

    def __getattr__(self, name):
        return getattr(self._library, name)

    def blend_steps(self, params, foot):
        key = (tuple(tuple(sorted(p.items())) for p in params), foot)
        if key not in self._blends:
            self._blends[key] = MemoBlends(self._library.blend_steps(params, foot))
        return self._blends[key]


class MemoBlends:
    def __init__(self, blends):
        self._blends, self._samples = blends, {}
        self.keytimes = blends.keytimes

    def sample(self, step, times):
        step, times = np.asarray(step), np.asarray(times, dtype=float)
        key = step.tobytes() + times.tobytes()
        if key not in self._samples:
            self._samples[key] = self._blends.sample(step, times)
        root, rot = self._samples[key]
        return root.copy(), rot.copy()


def run(synthesize, library, steps, locking, repeat):
    """Median wall and CPU seconds of `repeat` walks (after one warm-up), and the walk."""
    walls, cpus, blend_walls, blend_cpus = [], [], [], []
    walk = None
    for i in range(repeat + 1):
        if isinstance(library, TimedLibrary):
            library.wall = library.cpu = 0.0
        t, c = time.perf_counter(), time.process_time()
        walk = synthesize(library, steps, fps=60, foot_locking=locking)
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        if i == 0:
            continue
        walls.append(wall)
        cpus.append(cpu)
        blend_walls.append(getattr(library, "wall", 0.0))
        blend_cpus.append(getattr(library, "cpu", 0.0))
    med = lambda v: float(np.median(v))  # noqa: E731
    return {"wall": med(walls), "cpu": med(cpus), "min": min(walls), "blend_wall": med(blend_walls),
            "blend_cpu": med(blend_cpus), "walk_wall": med(np.subtract(walls, blend_walls)),
            "walk_cpu": med(np.subtract(cpus, blend_cpus))}, walk


def speed_table(library, label: str, repeat: int = 31, blend_ms: float = 0.2) -> list:
    """Print the speed table for `library` (see the module docstring); returns its rows."""
    from engine.walk import synthesize_walk
    from walk_metrics import twenty_steps

    steps = twenty_steps()
    n_steps = len(steps) - 1
    print(f"engine time of a {n_steps}-step walk at 60 fps ({label} library), median of {repeat} runs; "
          f"wall ms (CPU ms in brackets)")
    print(f"{'foot locking':<12} {'frames':>6} {'total ms':>16} {'frames/s':>9} {'blend ms':>15} {'walk ms':>15} "
          f"{'walk only ms':>12} {'walk frames/s':>13} {'projected ms':>12} {'projected frames/s':>18}")
    timed, memo = TimedLibrary(library), MemoLibrary(library)
    rows = []
    for locking in (False, True):
        full, walk = run(synthesize_walk, timed, steps, locking, repeat)
        alone, _ = run(synthesize_walk, memo, steps, locking, repeat)
        frames = walk.motion.frame_count
        projected = alone["wall"] + n_steps * blend_ms / 1000.0
        rows.append((locking, frames, full, alone, projected))
        print(f"{'on' if locking else 'off':<12} {frames:>6} {1000 * full['wall']:7.2f} ({1000 * full['cpu']:6.2f}) "
              f"{frames / full['wall']:9.0f} {1000 * full['blend_wall']:6.2f} ({1000 * full['blend_cpu']:6.2f}) "
              f"{1000 * full['walk_wall']:6.2f} ({1000 * full['walk_cpu']:6.2f}) {1000 * alone['wall']:12.2f} "
              f"{frames / alone['wall']:13.0f} {1000 * projected:12.2f} {frames / projected:18.0f}")
    print(f"\ntarget {TARGET_FPS:,} frames/s: a {rows[0][1]}-frame walk within {1000 * rows[0][1] / TARGET_FPS:.2f} ms of "
          f"engine time. 'walk only' = walk code with every blend sample memoised; 'projected' = walk only + "
          f"{n_steps} x {blend_ms:g} ms of blending.")
    for locking, frames, full, alone, projected in rows:
        budget = frames / TARGET_FPS
        print(f"  locking {'on ' if locking else 'off'}: total {full['wall'] / budget:5.2f}x the target time, "
              f"projected {projected / budget:5.2f}x; blend {100 * full['blend_wall'] / full['wall']:4.1f}% of the total; "
              f"walk code alone {alone['wall'] / budget:5.2f}x the whole budget")
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=31, help="timed runs per row (median)")
    parser.add_argument("--blend-ms", type=float, default=0.2, help="blend cost per step assumed for the projection")
    parser.add_argument("--library", default="default", choices=["default", "true"])
    parser.add_argument("--cache-dir", default=str(ROOT / "var" / "cache"))
    args = parser.parse_args()

    from walk_metrics import load_library

    speed_table(load_library(args.library, args.cache_dir), args.library, args.repeat, args.blend_ms)
    return 0


if __name__ == "__main__":
    sys.exit(main())
