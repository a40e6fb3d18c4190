"""Interpolation speed on a 50-example walking library and on the built-in `default` library: weights
per call, one step's blend and blend time per output frame, exact path vs fast path, in one run; also
build/refine time, fast-vs-exact difference, the fast path's memory and refinement errors.

    .venv/bin/python bench/bench_interpolation.py [--examples 50] [--repeat 200] [--fps 60] [--cache DIR]

Examples of the 50-example library are procedural steps (engine.procedural.generate_step) on a grid of
forward × lateral × turn. Times are medians over `--repeat` random parameter points (the machine may be
loaded: compare the ratios).
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from engine import quat  # noqa: E402
from engine.library import Example, Library, ParameterSpec  # noqa: E402
from engine.procedural import ANKLE_HEIGHT, HUMANOID_RIG, default_library, generate_step, humanoid_skeleton  # noqa: E402

RANGES = {"forward_m": (0.3, 1.0), "lateral_m": (0.05, 0.3), "rise_m": (0.0, 0.0), "turn_deg": (-30.0, 30.0)}


def grid_examples(count: int, fps: float) -> list[Example]:
    """`count` left steps on a forward × lateral × turn grid (5 × 2 × 5 for 50)."""
    shape = {50: (5, 2, 5)}.get(count) or (int(np.ceil(count ** (1 / 3))),) * 3
    axes = [np.linspace(*RANGES[n], k) for n, k in zip(("forward_m", "lateral_m", "turn_deg"), shape)]
    out = []
    for i, (f, l, t) in enumerate(itertools.islice(itertools.product(*axes), count)):
        p = {"forward_m": f, "lateral_m": l, "rise_m": 0.0, "turn_deg": t}
        motion, keys = generate_step(p, "left", fps)
        out.append(Example(f"step{i:03d}", "left", np.array([f, l, 0.0, t]), keys, motion))
    return out


def median_seconds(fn, args_list) -> float:
    times = []
    for a in args_list:
        t0 = time.perf_counter()
        fn(a)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--examples", type=int, default=50)
    ap.add_argument("--repeat", type=int, default=200)
    ap.add_argument("--fps", type=float, default=60.0)
    ap.add_argument("--cache", help="cache folder for the default library (default: a fresh temporary one)")
    args = ap.parse_args()

    specs = [ParameterSpec(n, "deg" if n.endswith("deg") else "m", lo, hi, 0.5 * (lo + hi)) for n, (lo, hi) in RANGES.items()]
    t0 = time.perf_counter()
    examples = grid_examples(args.examples, args.fps)
    t1 = time.perf_counter()
    lib = Library.build("bench", "Benchmark", humanoid_skeleton(), examples, specs, HUMANOID_RIG, ankle_height=ANKLE_HEIGHT)
    t2 = time.perf_counter()
    interp = lib._feet["left"]
    rng = np.random.default_rng(0)
    lo = np.array([r[0] for r in RANGES.values()])
    hi = np.array([r[1] for r in RANGES.values()])
    points = [dict(zip(lib.parameter_names, p)) for p in rng.uniform(lo, hi, size=(args.repeat, 4))]
    vectors = [lib.vector(p) for p in points]

    w_api = median_seconds(lambda p: lib.weights(p, "left"), points)
    w_raw = median_seconds(interp.weights, vectors)
    blend_only = median_seconds(lambda p: lib.blend(p, "left"), points)
    frames = [len(lib.blend(p, "left").frame_times(args.fps)) for p in points[:20]]
    per_step_frames = statistics.median(frames)
    few = points[: max(10, args.repeat // 10)]
    exact_step = median_seconds(lambda p: lib.blend(p, "left", exact=True).to_motion(args.fps), few)
    fast_step = median_seconds(lambda p: lib.blend(p, "left").to_motion(args.fps), points)

    worst_rad = worst_m = 0.0
    for p in few:
        a, b = lib.blend(p, "left", exact=True), lib.blend(p, "left")
        t = np.linspace(a.keytimes[0], a.keytimes[-1], 400)
        (ra, qa), (rb, qb) = a.sample(t), b.sample(t)
        worst_rad = max(worst_rad, float(quat.angle_between(qa, qb).max()))
        worst_m = max(worst_m, float(np.linalg.norm(ra - rb, axis=-1).max()))

    n, joints = len(interp.examples), lib.skeleton.joint_count
    print(f"library: {n} examples per foot x {joints} joints, {args.fps:g} fps, "
          f"{interp.pseudo_points.shape[0]} pseudo-examples per foot, grid {interp.grid.samples_per_interval.tolist()} "
          f"samples per keytime interval ({interp.grid.sample_count} in all)")
    print(f"generate examples {t1 - t0:.2f} s; build + refine (both feet, no cache) {t2 - t1:.2f} s")
    print()
    print(f"{'measure (median)':44s} {'exact':>12s} {'fast':>12s}")
    print(f"{'weights per call, Library.weights (API)':44s} {w_api * 1e6:10.1f} us {w_api * 1e6:10.1f} us")
    print(f"{'weights per call, w(p) array':44s} {w_raw * 1e6:10.1f} us {w_raw * 1e6:10.1f} us")
    print(f"{'Library.blend (weights + keytimes, no frames)':44s} {'-':>12s} {blend_only * 1e6:10.1f} us")
    print(f"{f'step to Motion ({per_step_frames:.0f} frames)':44s} {exact_step * 1e3:10.3f} ms {fast_step * 1e3:10.3f} ms")
    print(f"{'blend time per output frame':44s} {exact_step / per_step_frames * 1e6:10.1f} us "
          f"{fast_step / per_step_frames * 1e6:10.1f} us")
    print(f"{'output frames per second':44s} {per_step_frames / exact_step:12,.0f} {per_step_frames / fast_step:12,.0f}")
    print()
    print(f"fast vs exact over {len(few)} steps x 400 times: max rotation difference {worst_rad:.2e} rad, "
          f"max root difference {worst_m * 1e3:.3f} mm")
    rep = interp.report
    print(f"refinement ({rep.get('error_unit')}, {rep.get('validation_count')} validation points): "
          f"max {rep['max_error_before']:.4f} -> {rep['max_error_after']:.4f}, "
          f"mean {rep['mean_error_before']:.4f} -> {rep['mean_error_after']:.4f}")
    per = ", ".join(f"{name} {b:.3g} -> {a:.3g}" for name, b, a in
                    zip(lib.parameter_names, rep["max_abs_error_before"], rep["max_abs_error_after"]))
    print(f"  max abs per parameter: {per}")
    print()
    if args.cache:
        bench_default(args, Path(args.cache))
    else:
        with tempfile.TemporaryDirectory() as cache:
            bench_default(args, Path(cache))
    return 0


def rss_mb() -> float:
    """Resident set size of this process (MB), from /proc (0 where absent)."""
    try:
        return int(Path("/proc/self/statm").read_text().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6
    except (OSError, ValueError, IndexError):
        return 0.0


def fast_path_bytes(lib: Library) -> int:
    """Bytes of the arrays the fast path keeps for every foot, each shared array counted once."""
    seen, total = set(), 0
    for interp in lib._feet.values():
        w = interp.weights
        g = interp.grid
        for arr in (g.poses, g.common, g.generic, g.keytimes, w.a, w.r, w.centers, w.radii):
            if id(arr) not in seen:
                seen.add(id(arr))
                total += arr.nbytes
    return total


def bench_default(args, cache: Path) -> None:
    """The built-in library: per-step blend fast vs exact, per output frame, fast-vs-exact bound, memory."""
    before = rss_mb()
    t0 = time.perf_counter()
    lib = default_library(cache)  # first build (fit + refine unless the cache has it)
    t1 = time.perf_counter()
    first_hit = lib.cache_hit
    after = rss_mb()
    lib = default_library(cache)  # from the cache, as a service starts
    t2 = time.perf_counter()
    interp = lib._feet["left"]
    rng = np.random.default_rng(1)
    lo = np.array([p.min for p in lib.parameters])
    hi = np.array([p.max for p in lib.parameters])
    points = [dict(zip(lib.parameter_names, p)) for p in rng.uniform(lo, hi, size=(args.repeat, len(lo)))]
    feet = ["left", "right"] * (len(points) // 2 + 1)
    pairs = list(zip(points, feet))
    frames = statistics.median(len(lib.blend(p, f).frame_times(args.fps)) for p, f in pairs[:20])
    few = pairs[: max(10, args.repeat // 20)]
    blend_only = median_seconds(lambda pf: lib.blend(*pf), pairs)
    fast_step = median_seconds(lambda pf: lib.blend(*pf).to_motion(args.fps), pairs)
    exact_step = median_seconds(lambda pf: lib.blend(*pf, exact=True).to_motion(args.fps), few)

    # fast vs exact: the typical point, the corners, random points and examples' own points (left foot;
    # the right foot is its mirror image through the same arrays)
    typical = np.array([p.typical for p in lib.parameters])
    own = np.stack([e.params for e in interp.examples])[rng.choice(len(interp.examples), 10, replace=False)]
    probes = np.vstack([typical, lo, hi, rng.uniform(lo, hi, size=(20, len(lo))), own])
    worst_rad = worst_m = 0.0
    for point in probes:
        p = dict(zip(lib.parameter_names, point))
        a, b = lib.blend(p, "left", exact=True), lib.blend(p, "left")
        t = np.concatenate([a.frame_times(240.0), rng.uniform(a.keytimes[0], a.keytimes[-1], 600)])
        (ra, qa), (rb, qb) = a.sample(t), b.sample(t)
        worst_rad = max(worst_rad, float(quat.angle_between(qa, qb).max()))
        worst_m = max(worst_m, float(np.linalg.norm(ra - rb, axis=-1).max()))

    g = interp.grid
    shared = lib._feet["right"].grid.poses is g.poses
    print(f"default library: {len(interp.examples)} examples + {interp.pseudo_points.shape[0]} pseudo-examples per foot x "
          f"{lib.skeleton.joint_count} joints, {args.fps:g} fps, grid {g.samples_per_interval.tolist()} samples per "
          f"keytime interval ({g.sample_count} in all)")
    print(f"first build {t1 - t0:.2f} s ({'fit from the cache' if first_hit else 'fit + refine'}), "
          f"second build from the cache {t2 - t1:.2f} s")
    print()
    print(f"{'measure (median)':44s} {'exact':>12s} {'fast':>12s} {'exact/fast':>10s}")
    print(f"{'Library.blend (weights + keytimes, no frames)':44s} {'-':>12s} {blend_only * 1e6:10.1f} us")
    print(f"{f'one step blended to Motion ({frames:.0f} frames)':44s} {exact_step * 1e3:10.3f} ms {fast_step * 1e3:10.3f} ms "
          f"{exact_step / fast_step:10.1f}")
    print(f"{'blend time per output frame':44s} {exact_step / frames * 1e6:10.1f} us {fast_step / frames * 1e6:10.2f} us")
    print(f"{'output frames per second':44s} {frames / exact_step:12,.0f} {frames / fast_step:12,.0f}")
    print()
    print(f"fast vs exact over {len(probes)} points (typical, corners, random, examples) x "
          f"~{int(np.median([len(lib.blend(dict(zip(lib.parameter_names, q)), 'left').frame_times(240.0)) for q in probes[:3]])) + 600} "
          f"times: max rotation difference {worst_rad:.2e} rad, max root difference {worst_m * 1e3:.3f} mm")
    print(f"fast-path arrays: {fast_path_bytes(lib) / 1e6:.1f} MB for both feet (poses {g.poses.dtype} {g.poses.shape}: "
          f"samples x examples x columns that differ between examples, of {g.column_count}; "
          f"{'shared with the mirrored foot' if shared else 'one copy per foot'}); "
          f"RSS {before:.0f} -> {after:.0f} MB over the first build")


if __name__ == "__main__":
    sys.exit(main())
