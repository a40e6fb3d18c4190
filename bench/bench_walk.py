"""Engine speed of walk synthesis: a 20-step walk at 60 fps with and without foot locking; prints a table.

    .venv/bin/python bench/bench_walk.py [--repeat 31] [--library default|true]

Engine time only (library loaded and warm, no service). Each walk is split into the library's blend
(`library.blend_steps` + `StepBlends.sample`) and the walk code (everything else: validation, placement, joining,
timing, FK, foot locking, terrain checks, metrics). The walk code is also timed alone, with every blend sample
memoised. The four configurations run in round robin, `--repeat` rounds, so a slow spell of the (shared)
machine hits them alike; medians and the best round are printed, and the ratios to the target are the
figures to read. Target: 100,000 output frames per second of engine time."""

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

    def sample(self, step, times, toward=None, share=None):
        t, c = time.perf_counter(), time.process_time()
        out = self._blends.sample(step, times, toward, share)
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

    def sample(self, step, times, toward=None, share=None):
        step, times = np.asarray(step), np.asarray(times, dtype=float)
        key = step.tobytes() + times.tobytes() + (b"" if toward is None else np.asarray(toward).tobytes() + np.asarray(share).tobytes())
        if key not in self._samples:
            self._samples[key] = self._blends.sample(step, times, toward, share)
        root, rot = self._samples[key]
        return root.copy(), rot.copy()


def timed_walk(synthesize, library, steps, locking) -> tuple[dict, object]:
    """One walk: wall and CPU seconds, and the part of them spent blending (when `library` is timed)."""
    if isinstance(library, TimedLibrary):
        library.wall = library.cpu = 0.0
    t, c = time.perf_counter(), time.process_time()
    walk = synthesize(library, steps, fps=60, foot_locking=locking)
    out = {"wall": time.perf_counter() - t, "cpu": time.process_time() - c,
           "blend_wall": getattr(library, "wall", 0.0), "blend_cpu": getattr(library, "cpu", 0.0)}
    return out, walk


def speed_table(library, label: str, repeat: int = 31) -> list:
    """Print the speed table for `library` (see the module docstring); returns its rows."""
    from engine.walk import synthesize_walk
    from walk_metrics import twenty_steps

    steps = twenty_steps()
    n_steps = len(steps) - 1
    timed, memo = TimedLibrary(library), MemoLibrary(library)
    configs = [(timed, False), (timed, True), (memo, False), (memo, True)]
    samples = {i: [] for i in range(len(configs))}
    walks = {}
    # round robin, so a slow spell of the machine hits every configuration alike
    for r in range(repeat + 1):
        for i, (lib, locking) in enumerate(configs):
            sample, walks[i] = timed_walk(synthesize_walk, lib, steps, locking)
            if r:
                samples[i].append(sample)

    def median(i, key):
        return float(np.median([s[key] for s in samples[i]]))

    def best(i):
        return float(min(s["wall"] for s in samples[i]))

    print(f"engine time of a {n_steps}-step walk at 60 fps ({label} library), {repeat} rounds; wall ms (CPU ms in "
          f"brackets): median, and the best round")
    print(f"{'foot locking':<12} {'frames':>6} {'total ms':>16} {'frames/s':>9} {'best ms':>8} {'best frames/s':>13} "
          f"{'blend ms':>15} {'walk ms':>15} {'walk only ms':>12}")
    rows = []
    for locking in (False, True):
        i, m = int(locking), 2 + int(locking)
        frames = walks[i].motion.frame_count
        total, blend, alone = median(i, "wall"), median(i, "blend_wall"), median(m, "wall")
        walk_ms = float(np.median([s["wall"] - s["blend_wall"] for s in samples[i]]))
        walk_cpu = float(np.median([s["cpu"] - s["blend_cpu"] for s in samples[i]]))
        rows.append((locking, frames, total, best(i), blend, alone))
        print(f"{'on' if locking else 'off':<12} {frames:>6} {1000 * total:7.2f} ({1000 * median(i, 'cpu'):6.2f}) "
              f"{frames / total:9.0f} {1000 * best(i):8.2f} {frames / best(i):13.0f} "
              f"{1000 * blend:6.2f} ({1000 * median(i, 'blend_cpu'):6.2f}) {1000 * walk_ms:6.2f} ({1000 * walk_cpu:6.2f}) "
              f"{1000 * alone:12.2f}")
    print(f"\ntarget {TARGET_FPS:,} frames/s: a {rows[0][1]}-frame walk within {1000 * rows[0][1] / TARGET_FPS:.2f} ms of "
          f"engine time. 'blend' = library.blend_steps + StepBlends.sample; 'walk' = everything else; 'walk only' = "
          f"the walk code with every blend sample memoised.")
    for locking, frames, total, fastest, blend, alone in rows:
        budget = frames / TARGET_FPS
        print(f"  locking {'on ' if locking else 'off'}: median {total / budget:5.2f}x the target time, best round "
              f"{fastest / budget:5.2f}x; blend {100 * blend / total:4.1f}% of the total; walk code alone "
              f"{alone / budget:5.2f}x the whole budget")
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=31, help="timed rounds (median and best)")
    parser.add_argument("--library", default="default", choices=["default", "true"])
    parser.add_argument("--cache-dir", default=str(ROOT / "var" / "cache"))
    args = parser.parse_args()

    from walk_metrics import load_library

    speed_table(load_library(args.library, args.cache_dir), args.library, args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
