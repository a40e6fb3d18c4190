"""Random stepping stones, stairs, winding and rough walks with foot locking: footprints, swing clearance and pops.

    .venv/bin/python bench/terrain_sweep.py [--seeds 80] [--first 0] [--winding 60] [--rough 200]

Each seed is a course of 8 footprints on a heightfield: even seeds stones (gaps 0.4-0.8 m, tops within
±0.2 m, 0.28-0.4 m long), odd seeds stairs (risers 0.1-0.2 m, treads 0.32-0.4 m, up or down), at 30, 60 or
120 fps. A walk fails when a footprint is off by more than 1 cm, a standing ankle skates more than 5 mm, a
swing foot goes 1 cm into the terrain, or any joint turns faster than 1000°/s (a pop, not a motion). The winding
walks (level, 10 footprints at 60 fps, steps of 0.35-0.85 m turning up to ±15° and 5-30 cm wide) are also walked
without locking: how often locking makes a joint turn more than 1.1x faster than the free blend does. The rough
walks (no terrain; tests/walk_support.rough_course: rises up to 0.25 m a step, turns up to 30°) also fail with a
join faster than 1.5x the fastest inside a step. Each walk's roll-off slide: how far a rolling-off foot's ball or
toe tip slides on the ground at most (tests/walk_support.rolloff_slides)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

POP_DEG_S = 1000.0
CELL_M = 0.02


def course(seed: int) -> tuple[list[dict], dict, float]:
    """Footsteps, terrain and fps of one seed."""
    rng = np.random.default_rng(seed)
    n = 8
    stairs = seed % 2 == 1
    if stairs:
        riser, tread = rng.uniform(0.1, 0.2), rng.uniform(0.32, 0.40)
        z = np.concatenate([[0.0, 0.6], 0.6 + tread * np.arange(1, n - 1)])
        tops = np.concatenate([[0.0, 0.0], riser * np.arange(1, n - 1)])
        if rng.random() < 0.5:  # down instead of up
            tops = tops[::-1] - tops[-1]
    else:
        z = np.concatenate([[0.0], np.cumsum(rng.uniform(0.4, 0.8, n - 1))])
        tops = np.concatenate([[0.0], rng.uniform(-0.2, 0.2, n - 1)])
    fps = float(rng.choice([30.0, 60.0, 120.0]))
    xs = -0.5 + CELL_M * np.arange(51)
    zs = -0.6 + CELL_M * np.arange(int((z[-1] + 1.2) / CELL_M) + 1)
    heights = np.full((len(zs), len(xs)), tops.min() - 0.3)
    steps = []
    for i in range(n):
        x = 0.1 if i % 2 == 0 else -0.1
        if stairs:  # each tread from 9 cm behind its footprint's ankle to the next one's
            heights[zs >= z[i] - 0.09] = tops[i]
        else:
            half = rng.uniform(0.14, 0.2)
            heights[np.ix_(np.abs(zs - z[i] - 0.075) <= half, np.abs(xs - x) <= 0.13)] = tops[i]
        steps.append({"foot": "left" if i % 2 == 0 else "right",
                      "position": [x, float(tops[i]) if stairs else None, float(z[i])], "yaw_deg": 0.0})
    terrain = {"heightfield": {"origin": [float(xs[0]), float(zs[0])], "cell_m": CELL_M, "heights": heights.tolist()}}
    return steps, terrain, fps


def winding_course(seed: int) -> list[dict]:
    """Level footsteps of one winding walk (None where the random draw makes a step no one can take)."""
    rng = np.random.default_rng(10_000 + seed)
    pos, yaw, steps = np.zeros(2), 0.0, []
    for i in range(10):
        foot = "left" if i % 2 == 0 else "right"
        left = np.array([np.cos(yaw), -np.sin(yaw)])
        x, z = pos + (1.0 if foot == "left" else -1.0) * rng.uniform(0.025, 0.15) * left
        steps.append({"foot": foot, "position": [float(x), 0.0, float(z)], "yaw_deg": float(np.degrees(yaw))})
        yaw += np.radians(rng.uniform(-15.0, 15.0))
        pos = pos + rng.uniform(0.35, 0.85) * np.array([np.sin(yaw), np.cos(yaw)])
    return steps


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=80)
    parser.add_argument("--first", type=int, default=0)
    parser.add_argument("--winding", type=int, default=60, help="winding level walks after the terrain courses")
    parser.add_argument("--rough", type=int, default=200, help="rough walks (rises and turns, no terrain) after those")
    parser.add_argument("--cache-dir", default=str(ROOT / "var" / "cache"))
    args = parser.parse_args()

    from engine.footsteps import WalkError
    from engine.walk import synthesize_walk
    from walk_metrics import load_library

    sys.path.insert(0, str(ROOT / "tests"))
    from engine.feet import library_legs
    from walk_support import rolloff_slides, rough_course

    library = load_library("default", args.cache_dir)
    legs = library_legs(library)

    def slide(walk) -> float:  # how far a rolling-off foot's ball or toe tip slides on the ground, at most
        balls, tips = rolloff_slides(walk, legs)
        return max(balls + tips, default=0.0)

    rows = []
    for seed in range(args.first, args.first + args.seeds):
        steps, terrain, fps = course(seed)
        walk = synthesize_walk(library, steps, fps=fps, terrain=terrain)
        m = walk.metrics
        fastest = float(walk.motion.turn_speeds().max())
        failed = (m["footprint_horizontal_max_m"] > 0.01 or m["footprint_vertical_max_m"] > 0.01
                  or m["foot_skate_max_m"] > 0.005 or m["swing_terrain_penetration_max_m"] > 0.01 or fastest > POP_DEG_S)
        rows.append((seed, "stairs" if seed % 2 else "stones", fps, m, fastest, failed, slide(walk)))
    added = []  # winding walks: locked fastest / free fastest
    refused = {"winding": 0, "rough": 0}  # random draws with a step beyond reach (the engine's WalkError)
    for seed in range(args.winding):
        steps = winding_course(seed)
        try:
            walk = synthesize_walk(library, steps, fps=60.0)
        except WalkError:  # a step beyond reach: drawn again by the next seed
            refused["winding"] += 1
            continue
        m = walk.metrics
        fastest = float(walk.motion.turn_speeds().max())
        added.append(fastest / synthesize_walk(library, steps, fps=60.0, foot_locking=False).motion.turn_speeds().max())
        m["swing_terrain_penetration_max_m"] = 0.0
        failed = (m["footprint_horizontal_max_m"] > 0.01 or m["footprint_vertical_max_m"] > 0.01
                  or m["foot_skate_max_m"] > 0.005 or fastest > POP_DEG_S)
        rows.append((seed, "winding", 60.0, m, fastest, failed, slide(walk)))
    for seed in range(args.rough):
        steps, fps = rough_course(seed)
        try:
            walk = synthesize_walk(library, steps, fps=fps)
        except WalkError:
            refused["rough"] += 1
            continue
        m = walk.metrics
        fastest = float(walk.motion.turn_speeds().max())
        m["swing_terrain_penetration_max_m"] = 0.0
        failed = (m["footprint_horizontal_max_m"] > 0.01 or m["footprint_vertical_max_m"] > 0.01
                  or m["foot_skate_max_m"] > 0.005 or m["join_to_inside_ratio"] > 1.5 or fastest > POP_DEG_S)
        rows.append((seed, "rough", fps, m, fastest, failed, slide(walk)))

    print(f"\n{'seed':>5} {'course':<7} {'fps':>4} {'h max':>6} {'v max':>6} {'skate':>6} {'swing pen':>9} {'fastest':>8}")
    for seed, kind, fps, m, fastest, failed, _ in rows:
        if failed:
            print(f"{seed:>5} {kind:<7} {fps:>4.0f} {1000 * m['footprint_horizontal_max_m']:6.2f} "
                  f"{1000 * m['footprint_vertical_max_m']:6.2f} {1000 * m['foot_skate_max_m']:6.2f} "
                  f"{1000 * m['swing_terrain_penetration_max_m']:9.2f} {fastest:8.0f}")
    fastest = np.array([r[4] for r in rows])
    for kind in ("stones", "stairs", "winding", "rough"):
        sel = [r for r in rows if r[1] == kind]
        if not sel:
            continue
        f, slid = np.array([r[4] for r in sel]), 1000 * np.array([r[6] for r in sel])
        skipped = f" ({refused[kind]} more drawn were refused: a step beyond reach)" if refused.get(kind) else ""
        print(f"{kind}: {sum(r[5] for r in sel)} of {len(sel)} walks fail; fastest joint median {np.median(f):.0f}°/s, "
              f"worst {f.max():.0f}°/s; roll-off slide median {np.median(slid):.1f} mm, worst {slid.max():.1f} mm{skipped}")
    print(f"all: {sum(r[5] for r in rows)} of {len(rows)} fail (millimetres above; fastest in °/s); "
          f"{int(np.sum(fastest > POP_DEG_S))} with a joint over {POP_DEG_S:.0f}°/s")
    if added:
        added = np.array(added)
        print(f"winding, locked vs free blend's fastest joint turn: median {np.median(added):.2f}x, worst {added.max():.2f}x; "
              f"{int(np.sum(added > 1.1))} of {len(added)} over 1.1x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
