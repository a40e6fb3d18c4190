"""`stopy library ...`: `info PATH|ID` summarises a step library and its interpolation errors;
`export ID DIR` writes BVH clips + library.json."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from service.commands.output import write_folder
from service.settings import Settings


def register(subparsers) -> None:
    library = subparsers.add_parser("library", help="work with step libraries (info, export)")
    actions = library.add_subparsers(dest="library_command", required=True)
    register_info(actions)
    register_export(actions)


def register_info(actions) -> None:
    info = actions.add_parser(
        "info", help="parameters, example and pseudo-example counts, interpolation errors before/after refinement",
    )
    info.add_argument("library", metavar="PATH|ID",
                      help="a library folder (holding library.json), or an id: 'default' or a folder name in "
                      "STOPY_LIBRARY_DIR")
    info.add_argument("--json", action="store_true", help="print the summary as JSON")
    info.set_defaults(run=run_info)


def open_library(ref: str):
    """A library from a folder path, else by id (the built-in 'default' or one in STOPY_LIBRARY_DIR)."""
    folder = Path(ref)
    if os.path.lexists(folder / "library.json"):  # (one that is no regular file is said so by the load)
        from engine.library import Library

        cache = Path(Settings().cache_dir)
        cache.mkdir(parents=True, exist_ok=True)
        return Library.load(folder, cache_dir=cache)
    from service.commands.importer import LIBRARY_ID
    from service.commands.walk import load_library
    from service.settings import LIBRARY_ID_RULE

    if not LIBRARY_ID.fullmatch(ref):
        raise ValueError(f"{ref!r} is neither a library folder (holding library.json) nor a library id ({LIBRARY_ID_RULE})")
    return load_library(ref)


def summary(library) -> dict:
    """The JSON-ready figures `stopy library info` prints."""
    interp = library.interpolation
    own = [e for e in library.examples if not e.is_mirror_image]  # (an import's mirrors are stored as its own examples)
    feet = {}
    for foot, report in interp.get("feet", {}).items():
        feet[foot] = {
            "examples": sum(1 for e in library.examples if e.foot == foot),
            "pseudo_examples": report.get("pseudo_example_count", 0),
            **{k: report.get(k) for k in ("max_error_before", "max_error_after", "mean_error_before",
                                          "mean_error_after", "max_abs_error_before", "max_abs_error_after")},
        }
    return {
        "id": library.id,
        "title": library.title,
        "content_hash": library.content_hash(),
        "fps": library.fps,
        "joints": library.skeleton.joint_count,
        "parameters": [p.to_dict() for p in library.parameters],
        "example_count": len(library.examples),
        "own_example_count": len(own),
        "mirrored_example_count": len(library.examples) - len(own),
        "pseudo_example_count": interp.get("pseudo_example_count", 0),
        "error_unit": interp.get("error_unit"),
        "max_error_before": interp.get("max_error_before"),
        "max_error_after": interp.get("max_error_after"),
        "mean_error_before": interp.get("mean_error_before"),
        "mean_error_after": interp.get("mean_error_after"),
        "feet": feet,
        "interpolator_from_cache": bool(getattr(library, "cache_hit", False)),
    }


def _fmt(x) -> str:
    return "n/a" if x is None else f"{x:.4g}"


def format_summary(s: dict) -> str:
    lines = [f"library {s['id']}: {s['title']}", f"  content hash {s['content_hash'][:16]}, {s['joints']} joints, "
             f"{s['fps']:g} fps", "  parameters:"]
    for p in s["parameters"]:
        lines.append(f"    {p['name']} [{p['unit']}]  {p['min']:g} .. {p['max']:g}  (typical {p['typical']:g})")
    lines.append(f"  examples: {s['example_count']} ({s['own_example_count']} own, {s['mirrored_example_count']} mirrored)")
    lines.append(f"  pseudo-examples: {s['pseudo_example_count']}"
                 + "".join(f", {f} {v['pseudo_examples']}" for f, v in s["feet"].items()))
    if s["max_error_before"] is None:
        lines.append("  interpolation errors: not measured (no error measure for this library)")
    else:
        lines.append(f"  interpolation error ({s['error_unit']}, on validation points):")
        lines.append(f"    max  {_fmt(s['max_error_before'])} -> {_fmt(s['max_error_after'])}")
        lines.append(f"    mean {_fmt(s['mean_error_before'])} -> {_fmt(s['mean_error_after'])}")
        for foot, v in s["feet"].items():
            if v.get("max_abs_error_before"):
                per = ", ".join(f"{p['name']} {_fmt(b)} -> {_fmt(a)} {p['unit']}" for p, b, a in
                                zip(s["parameters"], v["max_abs_error_before"], v["max_abs_error_after"]))
                lines.append(f"    {foot} max per parameter: {per}")
    lines.append(f"  interpolator: {'from the cache' if s['interpolator_from_cache'] else 'fitted now'}")
    return "\n".join(lines)


def run_info(args: argparse.Namespace) -> int:
    try:
        library = open_library(args.library)
    except (OSError, ValueError) as error:
        print(f"stopy library info: {error}", file=sys.stderr)
        return 2
    s = summary(library)
    print(json.dumps(s, indent=2) if args.json else format_summary(s))
    return 0


def register_export(actions) -> None:
    export = actions.add_parser(
        "export", help="write a library as BVH clips plus library.json (the folder format `stopy serve` loads)",
    )
    export.add_argument("id", help="library id, e.g. the built-in 'default'")
    export.add_argument("folder", help="output folder: new, empty, or an earlier export (replaced whole)")
    export.set_defaults(run=run_export)


def run_export(args: argparse.Namespace) -> int:
    from service.commands.walk import load_library

    target = Path(args.folder)
    library_dir = Path(Settings().library_dir).resolve()
    if library_dir == target.resolve() or library_dir in target.resolve().parents:
        # an export there is served as a library, and one in a library's place replaced it (for good, unasked)
        print(f"stopy library export: {target} lies in the library folder (STOPY_LIBRARY_DIR, {library_dir}), where "
              "folders are served as libraries; export elsewhere (`stopy import` adds a library)", file=sys.stderr)
        return 2
    if target.exists() and not (target.is_dir() and (not any(target.iterdir()) or (target / "library.json").is_file())):
        print(f"stopy library export: {target} exists and is not an empty folder or a library; choose another",
              file=sys.stderr)
        return 2
    try:
        library = load_library(args.id)
        write_folder(target, library.save)  # an earlier export is replaced whole: no stale clips
        folder = target
    except (OSError, ValueError) as error:
        print(f"stopy library export: {error}", file=sys.stderr)
        return 2
    own = sum(1 for e in library.examples if getattr(e, "mirror_of", None) is None)
    print(f"{folder}: {own} clips and library.json ({len(library.examples)} examples with mirror images)")
    return 0
