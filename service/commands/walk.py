"""`stopy walk COURSE.json -o OUT.bvh|OUT.json [--library ID] [--fps N]`: synthesise a walk along a course."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from service.commands.importer import LIBRARY_ID
from service.commands.inputs import read_input
from service.commands.output import cannot_write, write_output
from service.settings import LIBRARY_ID_RULE, Settings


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
    if not LIBRARY_ID.fullmatch(library_id):  # a folder name in the library dir: no path
        raise ValueError(f"library id {library_id!r} must be {LIBRARY_ID_RULE}")
    settings = settings or Settings()
    cache = Path(settings.cache_dir)
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError:  # (said when the fit is not written there: a library loads without its cache)
        pass
    if library_id == "default":
        from engine.procedural import default_library

        return default_library(cache)
    folder = Path(settings.library_dir) / library_id
    if not folder.is_dir():
        raise FileNotFoundError(f"no library {library_id!r} (looked in {folder})")
    from engine.library import Library

    return Library.load(folder, cache_dir=cache, library_id=library_id)


def _refused(course: str, problems) -> int:
    """Print each (footstep, field, message) as the HTTP answer names it; exit status 2."""
    for footstep, field, message in problems:
        where = f"footsteps[{footstep}].{field}" if footstep is not None else field
        print(f"stopy walk: {course}: {where}: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from engine.bvh import write_bvh
    from engine.footsteps import WalkError
    from engine.walk import plan_walk, synthesize_walk
    from service.errors import unreadable_json, validation_items
    from service.models import WalkRequest

    out = Path(args.output)
    if out.suffix.lower() not in (".bvh", ".json"):
        print(f"stopy walk: output must end in .bvh or .json, got {out.name!r}", file=sys.stderr)
        return 2
    # The course is the HTTP walk body: the same model, the same limits (its size too: /dev/zero is no course)
    settings = Settings()
    try:
        data = read_input(args.course, settings.max_body_bytes)
        if len(data) > settings.max_body_bytes:
            raise ValueError(f"larger than {settings.max_body_bytes} bytes (the limit set by STOPY_MAX_BODY_BYTES)")
        text = data.decode("utf-8-sig")
        document = json.loads(text)  # a file that is no JSON (or nested or sized past any course) cannot be read
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as error:  # ValueError: bad JSON too
        reason = error.strerror if isinstance(error, OSError) and error.strerror else unreadable_json(error)
        print(f"stopy walk: cannot read course {args.course}: {reason}", file=sys.stderr)
        return 2
    if args.fps is not None and isinstance(document, dict) and "fps" in document:
        # --fps stands in for the course's own, checked by the server's limits below (a course's fps 300 was
        # refused though --fps 60 was given)
        text = json.dumps({key: value for key, value in document.items() if key != "fps"})
    try:
        course = WalkRequest.model_validate_json(text)
    except ValidationError as error:
        return _refused(args.course, [(item["footstep"], item["field"], item["message"]) for item in validation_items(error.errors())])
    if "format" in course.model_fields_set and f".{course.format}" != out.suffix.lower():
        # over HTTP `format` picks the answer; here the output's extension does, and the two must agree
        return _refused(args.course, [(None, "format", f"the course asks for {course.format!r} but the output is "
                                                        f"{out.name!r}: name it .bvh or .json, or leave format out")])
    fps = args.fps if args.fps is not None else course.fps
    problems = settings.walk_problems(course, fps)
    if problems:
        return _refused(args.course, [(None, f, m) for f, m in problems])
    try:
        library = load_library(args.library, settings)
    except (OSError, ValueError) as error:
        print(f"stopy walk: {error}", file=sys.stderr)
        return 2
    footsteps, checks = course.walk_arguments(settings.max_frames)
    checks.update(fps=fps, strict=checks["strict"] or args.strict)
    try:
        walk = synthesize_walk(library, plan_walk(library, footsteps, **checks),
                               foot_locking=course.foot_locking and not args.no_foot_locking)
    except WalkError as error:
        return _refused(args.course, [(e["footstep"], e["field"], e["message"]) for e in error.errors])
    except ValueError as error:  # the library's, not the course's: one that cannot walk (no legs, no ankle height)
        print(f"stopy walk: library {args.library!r}: {error}", file=sys.stderr)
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
