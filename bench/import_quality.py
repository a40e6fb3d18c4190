"""Capture import quality on the CMU files: heel strikes against the hand annotations, steps kept and
rejected, and walks of the example courses with a library imported from 35_01, low-passed (the default) and
as captured (`smooth_hz=0`); and how far a landing heel slides on the floor and the pelvis sways with that library and
the default one, on straight walks whose footprints lie 0-0.25 m apart across the way; and how fast its hips and
knees turn on tight stairs.

    .venv/bin/python bench/import_quality.py
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from engine.capture import CaptureError  # noqa: E402
from engine.contacts import detect_foot_contacts  # noqa: E402
from engine.feet import library_legs  # noqa: E402
from engine.gait import FEET, rig_indices  # noqa: E402
from engine.importer import import_capture, prepare_clips  # noqa: E402
from engine.procedural import default_library  # noqa: E402
from engine.segment import foot_points  # noqa: E402
from engine.walk import synthesize_walk  # noqa: E402

CMU_DIR = ROOT.parent / "shared" / "data" / "cmu"
ANNOTATIONS = json.loads((ROOT / "tests" / "data" / "cmu_contacts.json").read_text())


def strikes(name: str, text: str) -> dict[str, np.ndarray]:
    prep = prepare_clips([(name, text)])
    _, m, start = prep.clips[0]
    pts = foot_points(m, prep.rig)
    return {f: detect_foot_contacts(*pts[f], m.fps, f).strikes + start for f in FEET}


def stance_offsets(walk, footsteps, lib) -> np.ndarray:
    """Per step, the stance ankle's largest horizontal distance from its footprint in the step's first half."""
    idx = rig_indices(lib.skeleton, lib.rig)
    g = walk.motion.global_positions()
    out = []
    for step in walk.steps:
        fs = footsteps[step["footstep"] - 1]
        a, b = step["start_frame"], step["end_frame"]
        ankle = g[a : a + max(1, (b - a + 1) // 2), idx[f"{fs['foot']}_ankle"]]
        out.append(np.linalg.norm(ankle[:, [0, 2]] - np.asarray(fs["position"], dtype=float)[[0, 2]], axis=1).max())
    return np.array(out)


def main() -> int:
    if not CMU_DIR.is_dir():
        print(f"{CMU_DIR} is absent")
        return 1
    print("heel strikes vs hand annotations (120 fps; offsets detected - annotated, frames)")
    print(f"{'file':12s} {'foot':6s} {'annotated':>9s} {'within 3':>8s} {'max |off|':>9s}  unannotated detections")
    for name, ann in ANNOTATIONS["files"].items():
        det = strikes(name, (CMU_DIR / name).read_text())
        for foot in FEET:
            d = det[foot]
            offs = [int(d[np.argmin(np.abs(d - a))] - a) for a in ann[foot]]
            extra = [int(x) for x in d if min((abs(x - a) for a in ann[foot]), default=999) > 3]
            print(f"{name:12s} {foot:6s} {len(offs):9d} {sum(abs(o) <= 3 for o in offs):8d} "
                  f"{max(map(abs, offs), default=0):9d}  {extra} (uncertain: {ann['uncertain'][foot]})")
    print("\nimport per clip set")
    lib = None
    for names in (("35_01.bvh",), ("03_01.bvh",), ("131_01.bvh", "131_02.bvh")):
        t = time.perf_counter()
        try:
            library, summary = import_capture([(n, (CMU_DIR / n).read_text()) for n in names], library_id="bench")
        except CaptureError as e:
            print(f"{'+'.join(names):22s} refused in {time.perf_counter() - t:.2f} s: {e}")
            continue
        if lib is None:
            lib = library
        print(f"{'+'.join(names):22s} found {summary['steps_found']}, accepted {summary['steps_accepted']}, merged "
              f"{summary['steps_merged']}, rejected {len(summary['steps_rejected'])}, examples {summary['example_count']} "
              f"({len(summary['mirrored'])} mirrored), {time.perf_counter() - t:.2f} s; parameters "
              + ", ".join(f"{p['name']} {p['min']:.3f}..{p['max']:.3f}" for p in summary["parameters"]))
    if lib is None:
        return 0
    raw, _ = import_capture([("35_01.bvh", (CMU_DIR / "35_01.bvh").read_text())], library_id="bench", smooth_hz=0)
    sys.path.insert(0, str(ROOT / "tests"))
    from walk_support import crossing_over, landing_slides, pelvis_sway, rising_landings, stairs_course

    print("\nwalks of examples/*.json with the 35_01 library (metres; walk metrics + stance-ankle check; the fastest "
          "joint turn, degrees/s; landings 0.1 m or more up, over their last 0.15 s: how far the ankle goes above where "
          "it stands at heel strike, m, and how fast it comes down, m/s), low-passed at 10 Hz / as captured")
    print(f"{'course':14s} {'lock':5s} {'capture':9s} {'h_max':>7s} {'v_max':>7s} {'skate':>7s} {'stance':>7s} {'clamped':>8s} "
          f"{'fastest':>8s} {'over':>6s} {'down':>5s}")
    for path in sorted((ROOT / "examples").glob("*.json")):
        course = json.loads(path.read_text())
        for lock in (True, False):
            for label, library in (("10 Hz", lib), ("as is", raw)):
                w = synthesize_walk(library, course["footsteps"], fps=course.get("fps", 60), foot_locking=lock,
                                    terrain=course.get("terrain"))
                m = w.metrics
                fastest = float(w.motion.turn_speeds().max())
                rising = rising_landings(w, library_legs(library))
                landing = f"{rising[:, 0].max():6.3f} {rising[:, 1].max():5.2f}" if len(rising) else f"{'-':>6s} {'-':>5s}"
                print(f"{path.stem:14s} {str(lock):5s} {label:9s} {m['footprint_horizontal_max_m']:7.4f} "
                      f"{(m['footprint_vertical_max_m'] or 0):7.4f} {(m['foot_skate_max_m'] or 0):7.4f} "
                      f"{stance_offsets(w, course['footsteps'], library).max():7.4f} "
                      f"{sum(s['clamped'] for s in w.steps):3d}/{len(w.steps):<4d} {fastest:8.0f} {landing}")
    default = default_library(ROOT / "var" / "cache")
    print("\nstraight 0.72 m steps whose footprints lie `width` apart, with locking, 60 fps: per landing, how far (mm) its "
          "heel moves across the floor, within 1 mm of its footprint's level, before the step ends (median and worst); "
          "how far (cm) the pelvis sways from side to side, from the third step to the one before the last")
    print(f"{'width m':>7s} {'35_01 heel':>13s} {'sway':>5s} {'default heel':>13s} {'sway':>5s}")

    for width in (0.0, 0.05, 0.10, 0.15, 0.20, 0.25):
        cells = []
        for library in (lib, default):
            walk = synthesize_walk(library, crossing_over(-width / 2, 12, step_m=0.72))
            slides = landing_slides(walk, library_legs(library))
            cells.append(f"{1000 * np.median(slides):6.1f} {1000 * slides.max():6.1f} {100 * pelvis_sway(walk):5.1f}")
        print(f"{width:7.2f} {cells[0]:>19s} {cells[1]:>19s}")
    legs = list(rig_indices(lib.skeleton, lib.rig, [f"{f}_{r}" for f in FEET for r in ("hip", "knee")]).values())
    print("\ntight stairs with the 35_01 library (tests/walk_support.stairs_course: 10 stairs, footprints at the treads' "
          "centres), with locking: the hips' and knees' fastest turn, degrees/s")
    print(f"{'tread m':>7s} {'riser m':>7s} {'way':>4s} {'60 fps':>7s} {'120 fps':>7s}")
    for tread in (0.28, 0.32, 0.36):
        for riser in (0.12, 0.17, 0.20):
            for down in (False, True):
                footsteps, terrain = stairs_course(tread, riser, 10, down=down)
                speeds = [synthesize_walk(lib, footsteps, fps=fps, terrain=terrain).motion.turn_speeds()[:, legs].max()
                          for fps in (60, 120)]
                print(f"{tread:7.2f} {riser:7.2f} {'down' if down else 'up':>4s} {speeds[0]:7.0f} {speeds[1]:7.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
