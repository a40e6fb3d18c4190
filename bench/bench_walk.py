"""Engine speed of walk synthesis: a 20-step walk at 60 fps with and without foot locking; prints a table.

    .venv/bin/python bench/bench_walk.py [--repeat 31] [--library default|true] [--blas-threads 1]

Engine time only (library loaded and warm, no service), with one BLAS thread as the service runs it (`--blas-threads
0`: the BLAS library's own default). Each walk is split into the library's blend
(`library.blend_steps` + `StepBlends.sample`) and the walk code (everything else: validation, placement, joining,
timing, FK, foot locking, terrain checks, metrics). The walk code is also timed alone, with every blend sample
memoised. The four configurations run in round robin, `--repeat` rounds, so a slow spell of the (shared)
machine hits them alike; medians and the best round are printed, and the ratios to the target are the
figures to read. Target: 100,000 output frames per second of engine time.

A second table walks the same footsteps at 15 to 240 fps: a least-squares line through the medians up to 60 fps
splits each part's time into a cost per walk (whatever its frame count) and a cost per output frame. The target
is 10 us per frame all told. (Above 60 fps the blend grows faster than its frames: each step's gathered grid rows
no longer fit in the cache.)"""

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


def scaling_table(library, repeat: int = 11, rates=(15, 30, 60, 120, 240)) -> dict:
    """Print, per frame rate, the median ms of the blend and of the walk code (memoised) with and without
    locking, and the line ms = per_walk + per_frame * frames through those up to 60 fps; returns
    {part: (per_walk ms, per_frame us)}."""
    from engine.walk import synthesize_walk
    from walk_metrics import twenty_steps

    steps = twenty_steps()
    timed, memo = TimedLibrary(library), MemoLibrary(library)
    parts = ("blend", "walk code, free", "walk code, locked")
    samples = {(part, fps): [] for part in parts for fps in rates}
    frames = {}
    # round robin over the rates too, so a slow spell of the machine does not bend the line
    for r in range(repeat + 1):
        for fps in rates:
            walk_at = lambda *a, **k: synthesize_walk(*a, **{**k, "fps": fps})  # noqa: E731
            blend, walk = timed_walk(walk_at, timed, steps, False)
            free, _ = timed_walk(walk_at, memo, steps, False)
            locked, _ = timed_walk(walk_at, memo, steps, True)
            frames[fps] = walk.motion.frame_count
            if r:
                samples["blend", fps].append(blend["blend_wall"])
                samples["walk code, free", fps].append(free["wall"])
                samples["walk code, locked", fps].append(locked["wall"])
    medians = {part: [1000 * float(np.median(samples[part, fps])) for fps in rates] for part in parts}
    frames = [frames[fps] for fps in rates]
    print(f"\nthe same {len(steps) - 1} steps at {', '.join(str(r) for r in rates)} fps, {repeat} rounds each; median ms")
    print(f"{'part':<18} " + " ".join(f"{f'{n} frames':>11}" for n in frames) + f" {'ms per walk':>12} {'us per frame':>13}")
    fitted = [i for i, rate in enumerate(rates) if rate <= 60]
    out = {}
    for part in parts:
        per_frame, per_walk = np.polyfit(np.take(frames, fitted), np.take(medians[part], fitted), 1)
        out[part] = (float(per_walk), float(1000 * per_frame))
        print(f"{part:<18} " + " ".join(f"{m:11.2f}" for m in medians[part]) + f" {per_walk:12.2f} {1000 * per_frame:13.2f}")
    for lock, part in ((False, "walk code, free"), (True, "walk code, locked")):
        per_walk = out["blend"][0] + out[part][0]
        per_frame = out["blend"][1] + out[part][1]
        print(f"  locking {'on ' if lock else 'off'}: {per_walk:.2f} ms per walk + {per_frame:.1f} us per frame "
              f"(target: 10 us per frame all told, so {1e6 / per_frame:,.0f} frames/s even with nothing per walk)")
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=31, help="timed rounds (median and best)")
    parser.add_argument("--library", default="default", choices=["default", "true"])
    parser.add_argument("--cache-dir", default=str(ROOT / "var" / "cache"))
    parser.add_argument("--no-scaling", action="store_true", help="skip the table over frame rates")
    parser.add_argument("--blas-threads", type=int, default=1,
                        help="BLAS threads (1, as the service runs; 0: the BLAS library's default)")
    args = parser.parse_args()

    import scipy.linalg  # noqa: F401  (SciPy may bring a BLAS of its own: loaded first, so the limit covers it)
    from threadpoolctl import threadpool_limits
    from walk_metrics import load_library

    if args.blas_threads > 0:
        threadpool_limits(limits=args.blas_threads, user_api="blas")

    library = load_library(args.library, args.cache_dir)
    speed_table(library, args.library, args.repeat)
    if not args.no_scaling:
        scaling_table(library, max(args.repeat // 3, 5))
    return 0


if __name__ == "__main__":
    sys.exit(main())
