"""Parse the CMU BVH files with Stopy and with bvhio in one run; print median times and the ratio.

    .venv/bin/python bench/bench_bvh.py [--repeat N] [--bvhio-repeat N] [--clock wall|cpu] [FILE.bvh ...]

bvhio's `readAsBvh` is the like-for-like reference: it too returns the joint tree with
per-frame local positions and quaternion rotations. `readAsHierarchy` (which converts
further into a transform hierarchy) is shown for context.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from engine.bvh import read_bvh  # noqa: E402

CMU_DIR = ROOT.parent / "shared" / "data" / "cmu"


CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}  # cpu: less disturbed by a busy machine


def median_seconds(fn, repeat: int, clock=time.perf_counter) -> float:
    times = []
    for _ in range(repeat):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", type=Path)
    parser.add_argument("--repeat", type=int, default=15, help="Stopy runs per file (median)")
    parser.add_argument("--bvhio-repeat", type=int, default=3, help="bvhio runs per file (median)")
    parser.add_argument("--no-hierarchy", action="store_true", help="skip bvhio.readAsHierarchy (slow)")
    parser.add_argument("--clock", choices=sorted(CLOCKS), default="wall", help="wall time or process CPU time")
    args = parser.parse_args(argv)
    try:
        import bvhio
    except ImportError:
        print("bvhio is not installed: pip install -e '.[bench]'", file=sys.stderr)
        return 1
    files = args.files or sorted(CMU_DIR.glob("*.bvh"))
    if not files:
        print(f"no BVH files given and none in {CMU_DIR}", file=sys.stderr)
        return 1

    header = f"{'file':<12} {'KB':>6} {'frames':>6} {'stopy ms':>9} {'bvhio ms':>9} {'ratio':>7}"
    if not args.no_hierarchy:
        header += f" {'bvhio hier ms':>13} {'ratio':>7}"
    print(header)
    print("-" * len(header))
    total_stopy = total_bvhio = total_hier = 0.0
    for path in files:
        motion = read_bvh(path)  # warm-up (and the page cache)
        bvhio.readAsBvh(str(path))
        clock = CLOCKS[args.clock]
        stopy_s = median_seconds(lambda: read_bvh(path), args.repeat, clock)
        bvhio_s = median_seconds(lambda: bvhio.readAsBvh(str(path)), args.bvhio_repeat, clock)
        total_stopy += stopy_s
        total_bvhio += bvhio_s
        row = (
            f"{path.name:<12} {path.stat().st_size / 1024:>6.0f} {motion.frame_count:>6} "
            f"{stopy_s * 1e3:>9.1f} {bvhio_s * 1e3:>9.1f} {bvhio_s / stopy_s:>6.1f}x"
        )
        if not args.no_hierarchy:
            hier_s = median_seconds(lambda: bvhio.readAsHierarchy(str(path)), args.bvhio_repeat, clock)
            total_hier += hier_s
            row += f" {hier_s * 1e3:>13.1f} {hier_s / stopy_s:>6.1f}x"
        print(row)
    print("-" * len(header))
    row = f"{'all':<12} {'':>6} {'':>6} {total_stopy * 1e3:>9.1f} {total_bvhio * 1e3:>9.1f} {total_bvhio / total_stopy:>6.1f}x"
    if not args.no_hierarchy:
        row += f" {total_hier * 1e3:>13.1f} {total_hier / total_stopy:>6.1f}x"
    print(row)
    print(
        f"({args.clock} clock; medians of {args.repeat} Stopy / {args.bvhio_repeat} bvhio runs per file; "
        f"ratio = bvhio time / Stopy time; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
