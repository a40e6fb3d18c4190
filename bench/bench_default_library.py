"""The built-in `default` library: cold build (generate + fit + refine) and cached load times, step
generation speed, and the held-out interpolation error that chose the grid.

    .venv/bin/python bench/bench_default_library.py [--repeat 3] [--grids]

--grids also builds the alternative grids compared when DEFAULT_GRID was chosen (slow: minutes).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from engine.procedural import (  # noqa: E402
    DEFAULT_GRID,
    default_library,
    generate_step,
    interpolation_error,
    step_checks,
)

LO = np.array([0.3, 0.05, -0.3, -45.0])
HI = np.array([0.9, 0.35, 0.3, 45.0])
HELD_OUT = LO + (HI - LO) * np.random.default_rng(2026).random((30, 4))  # the points tests use

ALTERNATIVES = {
    "3x3x3x3 (default)": DEFAULT_GRID,
    "3x3x5x3": {**DEFAULT_GRID, "rise_m": (-0.3, -0.15, 0.0, 0.15, 0.3)},
    "3x2x4x3": {**DEFAULT_GRID, "lateral_m": (0.05, 0.35), "rise_m": (-0.3, -0.1, 0.1, 0.3)},
    "4x4x4x4": {"forward_m": (0.3, 0.5, 0.7, 0.9), "lateral_m": (0.05, 0.15, 0.25, 0.35),
                "rise_m": (-0.3, -0.1, 0.1, 0.3), "turn_deg": (-45.0, -15.0, 15.0, 45.0)},
}


CPU = {}  # measure name -> CPU seconds of the last run (wall time suffers when the machine is shared)


def timed(fn, *args, _label=None, **kwargs):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn(*args, **kwargs)
    if _label:
        CPU.setdefault(_label, []).append(time.process_time() - c0)
    return out, time.perf_counter() - t0


def quality(lib) -> dict:
    errors = interpolation_error(lib, HELD_OUT, "left")
    drift = []
    for point in HELD_OUT:
        params = dict(zip(lib.parameter_names, point))
        blend = lib.blend(params, "left")
        drift.append(step_checks(blend.to_motion(lib.fps), blend.keytimes - blend.keytimes[0], "left", params)["stance_drift_m"])
    return {"rms_cm": 100 * float(np.sqrt(np.mean(errors**2))), "max_cm": 100 * float(errors.max()),
            "drift_max_mm": 1000 * max(drift), "drift_mean_mm": 1000 * float(np.mean(drift))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--grids", action="store_true", help="also build and measure the alternative grids")
    args = ap.parse_args()

    gen = []
    for _ in range(args.repeat):
        _, dt = timed(lambda: [generate_step({"forward_m": f}, "left", 60) for f in (0.4, 0.6, 0.8)], _label="gen")
        gen.append(dt / 3)
    cold, warm = [], []
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as cache:
            lib, dt = timed(default_library, cache, _label="cold")
            cold.append(dt)
            again, dt = timed(default_library, cache, _label="warm")
            assert again.cache_hit
            warm.append(dt)
    q = quality(lib)
    own = sum(1 for e in lib.examples if e.mirror_of is None)
    print(f"default library: {own} generated steps per foot (+ mirrors), {lib.interpolation['pseudo_example_count']} "
          f"pseudo-examples, {lib.fps:g} fps")
    print(f"{'measure':44s} {'wall median':>12s} {'wall min':>10s} {'CPU median':>11s}")
    for name, values, label, unit in (("generate one step (60 fps)", gen, "gen", "ms"),
                                      ("cold build (generate, fit, refine)", cold, "cold", "s"),
                                      ("cached build (generate, fit from cache)", warm, "warm", "s")):
        scale = 1000.0 if unit == "ms" else 1.0
        cpu = statistics.median(CPU[label]) / (3 if label == "gen" else 1)
        print(f"{name:44s} {statistics.median(values) * scale:11.2f}{unit:>1s} {min(values) * scale:9.2f}{unit:>1s} "
              f"{cpu * scale:10.2f}{unit:>1s}")
    print(f"held-out (30 points) RMS root-relative joint error {q['rms_cm']:.2f} cm, max per step {q['max_cm']:.2f} cm; "
          f"raw-blend stance drift max {q['drift_max_mm']:.1f} mm, mean {q['drift_mean_mm']:.1f} mm")
    if args.grids:
        print(f"\n{'grid':20s} {'steps':>6s} {'cold s':>7s} {'RMS cm':>7s} {'max cm':>7s} {'drift max mm':>13s}")
        for name, grid in ALTERNATIVES.items():
            with tempfile.TemporaryDirectory() as cache:
                lib, dt = timed(default_library, cache, grid=grid)
            q = quality(lib)
            n = int(np.prod([len(v) for v in grid.values()]))
            print(f"{name:20s} {n:6d} {dt:7.1f} {q['rms_cm']:7.2f} {q['max_cm']:7.2f} {q['drift_max_mm']:13.1f}", flush=True)


if __name__ == "__main__":
    main()
