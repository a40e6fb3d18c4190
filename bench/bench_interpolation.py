"""Interpolation speed on a 50-example walking library: weights per call and blend per output frame,
exact path vs fast path, in one run; also build/refine time, fast-vs-exact difference and refinement errors.

    .venv/bin/python bench/bench_interpolation.py [--examples 50] [--repeat 200] [--fps 60]

Examples are procedural steps (engine.procedural.generate_step) on a grid of forward × lateral × turn.
Times are medians over `--repeat` random parameter points.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from engine import quat  # noqa: E402
from engine.library import Example, Library, ParameterSpec  # noqa: E402
from engine.procedural import ANKLE_HEIGHT, HUMANOID_RIG, generate_step, humanoid_skeleton  # noqa: E402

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
    row = median_seconds(interp.fast.row, vectors)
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
    print(f"{'one step blended (fast: A·aX + R·rX row)':44s} {'-':>12s} {row * 1e6:10.1f} us")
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
