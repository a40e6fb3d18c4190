"""`stopy import CLIP.bvh... --id NAME [--scale S] [--map JSON] [--smooth-hz HZ]`: capture -> a step library in the library folder."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from engine.bvh import bvh_text
from engine.capture import MIN_SMOOTH_HZ, SMOOTH_HZ
from engine.importer import import_capture
from engine.procedural import DEFAULT_ID
from service.commands.inputs import read_input
from service.commands.output import write_folder
from service.registry import squatter_problem
from service.settings import LIBRARY_ID_PATTERN, LIBRARY_ID_RULE, case_twin_problem, title_problem

LIBRARY_ID = re.compile(LIBRARY_ID_PATTERN)  # whole ids only (fullmatch): `$` also matches before a final newline


def register(subparsers) -> None:
    p = subparsers.add_parser("import", help="import walking capture (BVH) into a new step library")
    p.add_argument("clips", nargs="+", metavar="CLIP.bvh", help="BVH files of one performer and skeleton")
    p.add_argument("--id", required=True, dest="library_id", help="library id (letters, digits, _ . -)")
    p.add_argument("--title", default=None, help="human-readable title")
    p.add_argument("--scale", type=float, default=None, help="metres per file unit (default: guessed from the leg)")
    p.add_argument("--map", default=None, dest="mapping", metavar="JSON",
                   help='rig roles -> joint names, e.g. \'{"left_ankle": "L_Foot", ...}\' (or @file.json)')
    p.add_argument("--smooth-hz", type=float, default=SMOOTH_HZ, metavar="HZ",
                   help=f"low-pass cutoff for the capture's jitter before it is cut into steps, at least {MIN_SMOOTH_HZ:g} "
                        f"(default {SMOOTH_HZ:g}; 0: as captured)")
    p.add_argument("--replace", action="store_true", help="replace an existing library of that id")
    p.set_defaults(run=run)


def folders() -> tuple[Path, Path]:
    """Library and cache folders, from the settings the server reads too (STOPY_LIBRARY_DIR, STOPY_CACHE_DIR)."""
    from service.settings import Settings

    s = Settings()
    return Path(s.library_dir), Path(s.cache_dir)


def fail(message: str) -> int:
    print(f"stopy import: {message}", file=sys.stderr)
    return 2


def parse_mapping(text: str | None) -> dict | None:
    if text is None:
        return None
    if text.startswith("@"):
        text = read_input(text[1:]).decode("utf-8")
    value = json.loads(text)
    if not isinstance(value, dict):
        raise ValueError("--map must be a JSON object of role -> joint name")
    return value


def run(args) -> int:
    if not LIBRARY_ID.fullmatch(args.library_id):
        return fail(f"library id {args.library_id!r} must be {LIBRARY_ID_RULE}")
    if args.library_id == DEFAULT_ID:
        return fail(f"library id {DEFAULT_ID!r} is the built-in library; choose another id")
    if args.title is not None and (problem := title_problem(args.title)) is not None:
        return fail(f"--title {problem}")
    try:
        mapping = parse_mapping(args.mapping)
    except (OSError, ValueError, RecursionError) as e:
        from service.errors import unreadable_json

        return fail(f"--map is not valid: {unreadable_json(e)}")
    clips, given = [], {}
    for path in args.clips:
        name = Path(path).name
        if name in given:  # clips are named by their file names: the second would take the first's place
            return fail(f"clip {name!r} is given twice ({given[name]} and {path})")
        given[name] = path
        try:
            clips.append((name, bvh_text(read_input(path))))
        except OSError as e:
            return fail(f"cannot read {path}: {e.strerror or e}")
    target_root, cache = folders()
    taken = [DEFAULT_ID] + (sorted(p.name for p in target_root.iterdir()) if target_root.is_dir() else [])
    if (problem := case_twin_problem(args.library_id, taken)) is not None:
        return fail(problem)
    target = target_root / args.library_id
    if (problem := squatter_problem(target_root, args.library_id)) is not None:  # (--replace must not delete it)
        return fail(problem)
    if target.exists() and not args.replace:
        return fail(f"library {args.library_id!r} already exists in {target_root} (pass --replace to overwrite)")
    try:
        library, summary = import_capture(clips, library_id=args.library_id, scale=args.scale, mapping=mapping,
                                          cache_dir=cache, title=args.title, smooth_hz=args.smooth_hz)
    except ValueError as e:  # CaptureError, BVHError, RigError ...: the input is not usable walking capture
        return fail(str(e))

    def fill(folder: Path) -> None:
        library.save(folder)
        (folder / "import_summary.json").write_text(json.dumps(summary, indent=1, default=float))

    try:  # a reader never sees a half-written library; --replace swaps it whole
        write_folder(target, fill, replace=args.replace)
    except FileExistsError:  # imported by another process (the server, another import) meanwhile
        return fail(f"library {args.library_id!r} already exists in {target_root} (pass --replace to overwrite)")
    except OSError as e:
        return fail(f"cannot write into the library folder {target_root} (STOPY_LIBRARY_DIR): {e.strerror or e}")
    print(format_summary(summary, target))
    return 0


def format_summary(summary: dict, target: Path) -> str:
    """The import summary as readable text."""
    lines = [f"library {summary['library']!r} written to {target}", summary["unit"]]
    lines += [f"note: {n}" for n in summary["notes"][1:]]
    lines.append(f"ankle height {summary['ankle_height_m']} m; rig {json.dumps(summary['rig'])}")
    for c in summary["clips"]:
        lines.append(f"{c['name']}: {c['frames']} frames, {c['steps_found']} steps found, {c['steps_accepted']} accepted")
    lines.append(f"steps found {summary['steps_found']}, accepted {summary['steps_accepted']} "
                 f"(merged as near-duplicates {summary['steps_merged']}), rejected {len(summary['steps_rejected'])}")
    for s in summary["steps_rejected"]:
        lines.append(f"  rejected {s['name']} ({s['swing_foot']} swing): {s['reason']}")
    if summary["mirrored"]:
        lines.append(f"mirrored to the other foot: {', '.join(summary['mirrored'])}")
    lines.append(f"examples {summary['example_count']}; parameters:")
    for p in summary["parameters"]:
        lines.append(f"  {p['name']}: {p['min']:.3f} .. {p['max']:.3f} {p['unit']} (typical {p['typical']:.3f})")
    for n, v in summary["held_at_typical"].items():
        lines.append(f"  {n}: held at {v}")
    i = summary["interpolation"]
    names = [p["name"] for p in summary["parameters"]]
    for foot, report in sorted(i.get("feet", {}).items()):
        before, after = report.get("max_abs_error_before"), report.get("max_abs_error_after")
        if before is not None and after is not None:
            pairs = ", ".join(f"{n} {b:.4f} -> {a:.4f}" for n, b, a in zip(names, before, after))
            lines.append(f"  {foot} foot, largest realised-parameter error before -> after refinement: {pairs}")
    lines.append(f"interpolation error before/after refinement: max {i.get('max_error_before')} -> {i.get('max_error_after')}, "
                 f"mean {i.get('mean_error_before')} -> {i.get('mean_error_after')} ({i.get('error_unit', '')})")
    return "\n".join(lines)
