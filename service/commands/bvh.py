"""`stopy bvh info FILE.bvh [--frame N]`: what a BVH file holds, as JSON (exit 2 on a malformed file)."""

from __future__ import annotations

import argparse
import json
import sys
import warnings

from engine.bvh import BVHError, BVHWarning, read_bvh
from engine.units import guess_unit


def register(subparsers) -> None:
    bvh = subparsers.add_parser("bvh", help="inspect BVH files")
    actions = bvh.add_subparsers(dest="bvh_command", required=True)
    info = actions.add_parser("info", help="joints, frames, fps and channels of a BVH file, as JSON")
    info.add_argument("file", help="path to a .bvh file")
    info.add_argument(
        "--frame", type=int, default=None, metavar="N",
        help="also print every joint's global position at frame N (0-based, negative counts from the end), "
        "in the file's units",
    )
    info.set_defaults(run=run_info)


def info(path: str, frame: int | None = None) -> dict:
    """The JSON-ready summary `stopy bvh info` prints; raises BVHError / OSError / IndexError."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", BVHWarning)
        motion = read_bvh(path)
    for w in caught:
        print(f"{path}:{w.message}" if isinstance(w.message, BVHWarning) else str(w.message), file=sys.stderr)
    sk = motion.skeleton
    unit = guess_unit(sk)
    out = {
        "file": str(path),
        "joints": sk.joint_count,
        "joint_names": list(sk.names),
        "frames": motion.frame_count,
        "fps": motion.fps,
        "duration_s": motion.duration,
        "channels": sk.channel_count,
        "unit_guess": {"unit": unit.unit_name, "scale_to_m": unit.scale_to_m, "message": unit.message},
    }
    if frame is not None:
        if not -motion.frame_count <= frame < motion.frame_count:
            raise IndexError(f"--frame {frame} is outside the {motion.frame_count} frames (0..{motion.frame_count - 1})")
        positions = motion[frame % motion.frame_count : frame % motion.frame_count + 1].global_positions()[0]
        out["frame"] = frame % motion.frame_count
        out["positions"] = {name: [float(x) for x in p] for name, p in zip(sk.names, positions)}
    return out


def run_info(args: argparse.Namespace) -> int:
    try:
        out = info(args.file, args.frame)
    except BVHError as e:
        where = f"{args.file}:{e.line}" if e.line is not None else args.file
        print(f"{where}: {e.reason}", file=sys.stderr)
        return 2
    except (OSError, IndexError) as e:
        print(f"{args.file}: {e.strerror if isinstance(e, OSError) and e.strerror else e}", file=sys.stderr)
        return 2
    json.dump(out, sys.stdout, indent=2)
    sys.stdout.write("\n")
    return 0
