"""`stopy render IN.bvh|IN.json -o OUT.png`: a contact sheet (side and top views, footprints) of a motion."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from engine.terrain import Terrain, TerrainError
from service.render import RenderError, footprints_from_json, load_motion, read_json, render_contact_sheet


def register(subparsers) -> None:
    render = subparsers.add_parser("render", help="draw a step or walk (BVH or motion JSON) as a PNG contact sheet")
    render.add_argument("input", help="a .bvh file or a motion JSON file (e.g. the answer of `stopy walk`)")
    render.add_argument("-o", "--output", required=True, help="PNG file to write")
    render.add_argument("--figures", type=int, default=None, help="number of stick figures (default: one per ~0.18 s)")
    render.add_argument("--footsteps", default=None,
                        help="course JSON whose footsteps (and terrain, if it has one) to draw (default: the input's own "
                             "footsteps, or those detected from the feet)")
    render.add_argument("--title", default=None)
    render.set_defaults(run=run)


def run(args) -> int:
    if Path(args.output).suffix.lower() != ".png":
        print(f"stopy render: output must end in .png, got {Path(args.output).name!r}", file=sys.stderr)
        return 2
    try:
        motion, footprints = load_motion(args.input)
        terrain = None
        if args.footsteps:
            course = read_json(args.footsteps, "not a course JSON file")
            if not isinstance(course, dict) or not isinstance(course.get("footsteps"), list):
                raise RenderError(f"{args.footsteps}: a course is an object with a list of 'footsteps'")
            footprints = footprints_from_json(course)
            try:
                terrain = Terrain.from_spec(course.get("terrain"))
            except TerrainError as e:
                raise RenderError(f"{args.footsteps}: terrain.{e.field} {e.message}") from None
        if args.figures is not None and args.figures < 1:
            raise RenderError("--figures must be at least 1")
        out = render_contact_sheet(motion, args.output, footprints=footprints, figures=args.figures,
                                   title=args.title or Path(args.input).name, terrain=terrain)
    except OSError as e:  # (it printed Python's "[Errno 2] ...")
        print(f"stopy render: {e.filename or args.input}: {e.strerror or e}", file=sys.stderr)
        return 2
    except (RenderError, json.JSONDecodeError, ValueError) as e:
        print(f"stopy render: {e}", file=sys.stderr)
        return 2
    print(out)
    return 0
