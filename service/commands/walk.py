"""`stopy walk COURSE.json -o OUT.bvh|OUT.json [--library ID] [--fps N]`: synthesise a walk along a course."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from service.commands.importer import LIBRARY_ID
from service.commands.output import cannot_write, write_output
from service.settings import Settings


def register(subparsers) -> None:
    walk = subparsers.add_parser(
        "walk", help="synthesise a walk along a course (the HTTP walk body) into a BVH or JSON file",
        description="Reads a course {\"footsteps\": [...], \"fps\": 60, \"terrain\": {...}} and writes the walk. "
        "Exit status 2 on invalid input (the message names the footstep and field).",
    )
    walk.add_argument("course", help="course JSON file: footsteps, optional fps, terrain, foot_locking, strict")
    walk.add_argument("-o", "--output", required=True, help="output file: .bvh (animation) or .json (frames, steps, metrics)")
    walk.add_argument("--library", default="default", metavar="ID", help="library id (default: the built-in 'default')")
    walk.add_argument("--fps", type=float, default=None, metavar="N", help="frames per second (default: the course's, else 60)")
    walk.add_argument("--no-foot-locking", action="store_true", help="leave the feet where the blended steps put them")
    walk.add_argument("--strict", action="store_true", help="refuse steps outside the library's domain instead of clamping")
    walk.add_argument("--metrics", action="store_true", help="print the walk's metrics as JSON on stdout")
    walk.set_defaults(run=run)


def load_library(library_id: str, settings: Settings | None = None):
    """The built-in `default` library or an imported one from the library dir (same settings as the server)."""
    settings = settings or Settings()
    cache = Path(settings.cache_dir)
    cache.mkdir(parents=True, exist_ok=True)
    if library_id == "default":
        from engine.procedural import default_library

        return default_library(cache)
    folder = Path(settings.library_dir) / library_id
    if not folder.is_dir():
        raise FileNotFoundError(f"no library {library_id!r} (looked in {folder})")
    from engine.library import Library

    return Library.load(folder, cache_dir=cache)


def run(args: argparse.Namespace) -> int:
    from engine.bvh import write_bvh
    from engine.walk import WalkError, synthesize_walk

    out = Path(args.output)
    if out.suffix.lower() not in (".bvh", ".json"):
        print(f"stopy walk: output must end in .bvh or .json, got {out.name!r}", file=sys.stderr)
        return 2
    try:
        course = json.loads(Path(args.course).read_bytes().decode("utf-8-sig"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as error:  # ValueError: bad JSON too
        reason = error.strerror if isinstance(error, OSError) and error.strerror else error
        print(f"stopy walk: cannot read course {args.course}: {reason}", file=sys.stderr)
        return 2
    problem = None
    if not isinstance(course, dict) or "footsteps" not in course:
        problem = "a course is an object with 'footsteps'"
    elif not isinstance(course["footsteps"], list):
        problem = "footsteps must be a list of footsteps"
    else:
        problem = next((f"{flag} must be true or false" for flag in ("foot_locking", "strict")
                        if flag in course and not isinstance(course[flag], bool)), None)
    if problem:
        print(f"stopy walk: {args.course}: {problem}", file=sys.stderr)
        return 2
    if not LIBRARY_ID.match(args.library):
        print(f"stopy walk: library id {args.library!r} must be 1-64 letters, digits, '_', '.' or '-'", file=sys.stderr)
        return 2
    try:
        library = load_library(args.library)
    except (OSError, ValueError) as error:
        print(f"stopy walk: {error}", file=sys.stderr)
        return 2
    fps = args.fps if args.fps is not None else course.get("fps", 60)
    try:
        walk = synthesize_walk(
            library, course["footsteps"], fps=fps, terrain=course.get("terrain"),
            foot_locking=not args.no_foot_locking and course.get("foot_locking", True),
            strict=args.strict or course.get("strict", False),
        )
    except WalkError as error:
        for e in error.errors:
            where = f"footsteps[{e['footstep']}].{e['field']}" if e["footstep"] is not None else e["field"]
            print(f"stopy walk: {args.course}: {where}: {e['message']}", file=sys.stderr)
        return 2
    if out.suffix.lower() == ".bvh":
        data = write_bvh(walk.motion).encode()
    else:
        from service.payloads import dumps, motion_payload

        data = dumps(motion_payload(args.library, walk.motion, walk.steps, walk.metrics))
    try:
        write_output(out, data)
    except OSError as error:
        return cannot_write("walk", out, error)
    m = walk.metrics
    print(
        f"{out}: {walk.motion.frame_count} frames at {walk.motion.fps:g} fps, {len(walk.steps)} steps; "
        f"footprints within {1000 * m['footprint_horizontal_max_m']:.1f} mm (horizontal) / "
        f"{1000 * m['footprint_vertical_max_m']:.1f} mm (vertical), skate {1000 * m['foot_skate_max_m']:.1f} mm",
        file=sys.stderr,
    )
    if args.metrics:
        from service.payloads import dumps

        sys.stdout.write(dumps(m).decode() + "\n")
    return 0
