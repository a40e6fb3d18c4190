"""Step libraries: examples with parameters and keytimes, mirrored to the other foot, with a fitted and
refined interpolator per foot that is cached on disk by content hash. Not specific to walking.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import stat
import sys
import warnings
from collections.abc import Mapping, Sequence
import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import quat
from .blend import ClipBank, FastBlender, GenericGrid, StepBlend, StepBlends, exact_step
from .cachefile import save_npz
from .gait import FEET, FlatFoot, WalkingStepMeasure
from .motion import Motion
from .refine import RefineSettings, refine
from .skeleton import Skeleton
from .text import quoted
from .timewarp import stack_keytimes, validate_keytimes
from .values import is_real
from .weights import CardinalWeights

ALGORITHM_VERSION = 4  # bump when fitting, refinement or the grid change what a cache file holds
LIBRARY_FILE = "library.json"
FORMAT = "stopy-library/1"
SAVE_PRECISION = 9  # decimals of the BVH clips a library is saved as (fits and hashes see these values)
DOMAIN_SLACK = 1e-9  # a parameter this close outside the domain is on its edge, not clamped (rounding)
FPS_TOLERANCE = 1e-4  # a library's fps is its clips' frame rate, as a BVH frame time of 6 or 7 digits gives it
MIN_STEP_S = 0.1  # an example step lasts at least this long from its first keytime to its last (walking: 0.5-0.6 s)


class LibraryError(ValueError):
    """A library that cannot be built or read, with the reason."""


@dataclass
class ParameterSpec:
    name: str
    unit: str
    min: float
    max: float
    typical: float

    def to_dict(self) -> dict:
        return {"name": self.name, "unit": self.unit, "min": self.min, "max": self.max, "typical": self.typical}


@dataclass
class Example:
    """`foot` is the swing foot (or a generic variant label); `params` in the order of Library.parameters."""

    name: str
    foot: str
    params: np.ndarray
    keytimes: np.ndarray
    motion: Motion
    mirror_of: str | None = None  # the example this one is the mirror image of

    @property
    def is_mirror_image(self) -> bool:
        """Made by mirror_example: by this library, or stored as an example of its own (an import's mirrors)."""
        return self.mirror_of is not None or self.name.endswith(MIRRORED_SUFFIX)


@dataclass
class PseudoExample:
    params: np.ndarray  # (d,)
    weights: np.ndarray  # (n,) target weights of the foot's examples


# ---------------------------------------------------------------------------------------------- mirroring
MIRRORED_SUFFIX = ".mirrored"  # of a mirror image's name
_SIDE_PATTERNS = [
    (re.compile(r"Left"), "Left", "Right"),
    (re.compile(r"left"), "left", "right"),
    (re.compile(r"LEFT"), "LEFT", "RIGHT"),
    (re.compile(r"(?<![A-Za-z])L(?=[_.\-]|[A-Z][a-z])"), "L", "R"),  # L_Arm, L.Arm, LThigh
    (re.compile(r"(?<=[_.\-])L$"), "L", "R"),  # Arm_L, Arm.L
    (re.compile(r"(?<![A-Za-z])l(?=[A-Z])"), "l", "r"),  # lThigh, lShldr
]


def _swap_side(name: str) -> list[str]:
    """Candidate mirror names: every way of swapping one side marker (left <-> right) in `name`."""
    out = []
    for pattern, left, right in _SIDE_PATTERNS:
        other = re.compile(pattern.pattern.replace(left, right))
        for pat, new in ((pattern, right), (other, left)):
            for m in pat.finditer(name):
                out.append(name[: m.start()] + new + name[m.end() :])
    return out


def mirror_joint_map(names: Sequence[str]) -> np.ndarray:
    """For each joint, the index of its left/right partner by name (itself when it has none)."""
    index = {n: i for i, n in enumerate(names)}
    out = np.arange(len(names))
    for i, n in enumerate(names):
        partner = next((index[c] for c in _swap_side(n) if c in index and c != n), None)
        if partner is not None:
            out[i] = partner
    return out


def mirror_motion(motion: Motion, joint_map: np.ndarray | None = None) -> Motion:
    """Reflection across the sagittal (YZ) plane: positions x -> -x, quaternions (x,y,z,w) -> (x,-y,-z,w),
    left and right joints exchanged. Exact for a skeleton whose rest pose is itself symmetric."""
    jm = mirror_joint_map(motion.skeleton.names) if joint_map is None else joint_map
    flip_v = np.array([-1.0, 1.0, 1.0])
    flip_q = np.array([1.0, -1.0, -1.0, 1.0])
    trans = None if motion.translations is None else motion.translations[:, jm] * flip_v
    return Motion(motion.skeleton, motion.fps, motion.root_positions * flip_v, motion.rotations[:, jm] * flip_q, trans)


def mirror_example(example: Example, joint_map: np.ndarray | None = None) -> Example:
    """The same step for the other foot; parameters are outward-positive, so they stay the same."""
    other = "right" if example.foot == "left" else "left"
    return Example(f"{example.name}{MIRRORED_SUFFIX}", other, example.params.copy(), example.keytimes.copy(),
                   mirror_motion(example.motion, joint_map), mirror_of=example.name)


# ---------------------------------------------------------------------------------------------- interpolator
class FootInterpolator:
    """One foot's examples, their generic-time grid, weights (with pseudo-examples) and the fast blender."""

    def __init__(self, foot: str, examples: list[Example], weights: CardinalWeights, grid: GenericGrid,
                 pseudo_points: np.ndarray, pseudo_weights: np.ndarray, report: dict):
        self.foot = foot
        self.examples = examples
        self.weights = weights
        self.grid = grid
        self.fast = FastBlender(grid, weights)
        self.pseudo = [PseudoExample(p, w) for p, w in zip(pseudo_points, pseudo_weights)]
        self.pseudo_points = np.asarray(pseudo_points, dtype=float).reshape(-1, len(examples[0].params))
        self.pseudo_weights = np.asarray(pseudo_weights, dtype=float).reshape(-1, len(examples))
        self.report = report
        self.keytimes = np.stack([e.keytimes for e in examples])
        self.clips = ClipBank([e.motion for e in examples])  # for the exact path

    def to_arrays(self) -> dict[str, np.ndarray]:
        prefix = f"{self.foot}/"
        out = self.weights.to_arrays(prefix)
        if self.grid.columns is None:  # a mirrored grid is rebuilt from its twin's
            out.update(self.grid.to_arrays(prefix + "grid/"))
        out[prefix + "pseudo_points"] = self.pseudo_points
        out[prefix + "pseudo_weights"] = self.pseudo_weights
        out[prefix + "report"] = np.array(json.dumps(self.report))
        return out


def _realised_function(grid: GenericGrid, measure, foot: str, names: list[str]):
    """weights (C, n) -> what the blends with those weights measure as, (C, d); blends only the needed poses."""
    roots, rots = grid.keytime_examples(measure.keytime_indices)

    def realised(w: np.ndarray) -> np.ndarray:
        w = np.atleast_2d(w)
        root = np.tensordot(w, roots, axes=1)
        rot = quat.normalize(np.tensordot(w, rots, axes=1))
        return measure(grid.skeleton, foot, root, rot, names)

    return realised


# ---------------------------------------------------------------------------------------------- library
class Library:
    """A family of example motions (a walking step, a reach, ...) interpolated by parameters, per foot."""

    def __init__(self):  # use Library.build or Library.load
        self.id = ""
        self.title = ""
        self.skeleton: Skeleton | None = None
        self.fps = 0.0
        self.parameters: list[ParameterSpec] = []
        self.examples: list[Example] = []
        self.rig: dict[str, str] = {}
        self.ankle_height: float | None = None
        self.flat_foot: FlatFoot | None = None  # how a foot on its heel is measured (see engine.gait.FlatFoot)
        self.interpolation: dict = {}
        self.settings: dict = {}
        self.cache_hit = False
        self._feet: dict[str, FootInterpolator] = {}
        self._hash = ""

    # ------------------------------------------------------------------ building
    @classmethod
    def build(
        cls,
        id: str,
        title: str,
        skeleton: Skeleton,
        examples: Sequence[Example],
        parameters: Sequence[ParameterSpec],
        rig: Mapping[str, str] | None = None,
        *,
        fps: float | None = None,
        ankle_height: float | None = None,
        mirror: bool | None = None,
        samples_per_interval: int | None = None,
        refine_settings: RefineSettings | None = None,
        error_measure="auto",
        flat_foot: FlatFoot | None = None,
        cache_dir: str | os.PathLike | None = None,
    ) -> Library:
        """Validate, mirror, fit and refine (or take the fit from the cache).

        mirror: None mirrors one foot's examples to a foot that has none; True adds the mirror images
        of every example to the other foot as well; False never mirrors.
        error_measure: "auto" = the walking measure when the rig names both feet and an ankle height is
        given, else no refinement; None = no refinement; or an object with `keytime_indices` and
        `__call__(skeleton, foot, roots, rotations, parameter_names)`.
        flat_foot: the feet's flat geometry, for the walking measure (footprints of feet on their heels).
        """
        lib = cls()
        lib.id, lib.title, lib.skeleton = str(id), str(title), skeleton
        lib.parameters = [p if isinstance(p, ParameterSpec) else ParameterSpec(**p) for p in parameters]
        lib.rig = dict(rig or {})
        lib.ankle_height = None if ankle_height is None else float(ankle_height)
        lib.flat_foot = flat_foot
        examples = list(examples)
        _validate(skeleton, examples, lib.parameters)
        _validate_settings(examples[0].motion.skeleton, lib.rig, fps, lib.ankle_height)
        # Fit and hash the examples exactly as `save` writes them, so a saved library loads with the same
        # content hash and finds its fit in the cache.
        examples = [e if e.mirror_of is not None else _as_saved(e) for e in examples]
        lib.skeleton = examples[0].motion.skeleton
        rates = sorted({float(e.motion.fps) for e in examples})
        if fps is not None and not any(abs(fps - rate) <= FPS_TOLERANCE * rate for rate in rates):
            raise LibraryError(f"fps {fps:.10g} is not the frame rate of its examples' clips "
                               f"({', '.join(f'{rate:g}' for rate in rates)} fps)")
        lib.fps = float(fps or examples[0].motion.fps)
        measure = _resolve_measure(error_measure, lib.rig, lib.ankle_height, flat_foot)
        settings = refine_settings or RefineSettings()
        lib.settings = {
            "mirror": mirror,
            "samples_per_interval": None if samples_per_interval is None else np.atleast_1d(samples_per_interval).tolist(),
            "refine": settings.to_dict(),
            "error_measure": None if measure is None else _describe(measure),
        }
        lib.examples = _with_mirrors(examples, mirror)
        for foot in FEET:
            count = sum(e.foot == foot for e in lib.examples)
            if count > MAX_EXAMPLES_PER_FOOT:
                raise LibraryError(f"{count} examples of the {foot} foot (mirror images included): a library holds at most "
                                   f"{MAX_EXAMPLES_PER_FOOT} a foot")
        lib._hash = lib._compute_hash()
        cached = _read_cache(cache_dir, lib._hash)
        names = [p.name for p in lib.parameters]
        twin_grid = None
        for foot in FEET:
            foot_examples = [e for e in lib.examples if e.foot == foot]
            if not foot_examples:
                continue
            twin = lib._feet.get("left") if foot == "right" else None
            motions, keytimes = [e.motion for e in foot_examples], np.stack([e.keytimes for e in foot_examples])
            if twin is not None and _mirrors_of(foot_examples, twin.examples) and twin_grid is not None:
                grid = twin_grid.mirrored(motions, mirror_joint_map(skeleton.names))
            else:
                grid = None if cached is None else GenericGrid.from_arrays(motions, keytimes, cached, f"{foot}/grid/")
                if grid is None:
                    grid = GenericGrid(motions, keytimes, samples_per_interval)
            twin_grid = grid if foot == "left" else None
            interp = None if cached is None else _cached_interpolator(cached, foot, foot_examples, grid, len(names))
            if cached is not None and interp is None:  # refitted, and the cache written anew
                warnings.warn(f"ignoring the interpolator cache {_cache_path(cache_dir, lib._hash)}: it does not fit "
                              f"this library's {foot} examples; fitting them again")
                cached = None
                if grid.keytime_samples is None:  # (the cache's, or its twin's): the fit needs the samples
                    grid = GenericGrid(motions, keytimes, samples_per_interval)
                    twin_grid = grid if foot == "left" else None
            if interp is None and twin is not None and _mirrors_of(foot_examples, twin.examples) and (
                measure is None or getattr(measure, "mirror_symmetric", False)
            ):
                # the mirror images of the other foot's examples, measured by a mirror-symmetric measure:
                # the same points and the same refinement, so reuse them
                interp = FootInterpolator(foot, foot_examples, twin.weights, grid, twin.pseudo_points,
                                          twin.pseudo_weights, {**twin.report, "mirrored_from": twin.foot})
            elif interp is None:
                interp = _fit_foot(lib, foot, foot_examples, grid, measure, settings, names)
            lib._feet[foot] = interp
        for interp in lib._feet.values():
            interp.grid.release()  # fitted: refinement was the only user of the float64 keytime samples
        lib.cache_hit = cached is not None
        if cached is None:
            _write_cache(cache_dir, lib._hash, lib._feet.values())
        lib.interpolation = _summarise(lib._feet)
        return lib

    # ------------------------------------------------------------------ queries
    @property
    def feet(self) -> dict[str, dict[str, str]]:
        """Ankle and toe joint names per foot (from the rig), for the feet the rig names."""
        return {
            f: {"ankle": self.rig[f"{f}_ankle"], "toe": self.rig[f"{f}_toe"]}
            for f in FEET
            if f"{f}_ankle" in self.rig and f"{f}_toe" in self.rig
        }

    @property
    def pseudo_examples(self) -> dict[str, list[PseudoExample]]:
        return {f: interp.pseudo for f, interp in self._feet.items()}

    @property
    def parameter_names(self) -> list[str]:
        return [p.name for p in self.parameters]

    def examples_for(self, foot: str) -> list[Example]:
        return self._interp(foot).examples

    def clamp(self, params: Mapping[str, float]) -> tuple[dict[str, float], bool]:
        """Every parameter of the spec, missing ones at `typical`, clamped to [min, max]; -> (values, clamped?).
        Names the library does not know are ignored (a library may vary only some parameters). A value within
        DOMAIN_SLACK of the domain is not counted as clamped: a step measured from footprints on the domain's edge
        (0.3 m ahead, say) comes out a rounding error outside it."""
        out, clamped = {}, False
        for spec in self.parameters:
            v = float(params.get(spec.name, spec.typical))
            if not np.isfinite(v):
                raise LibraryError(f"parameter {spec.name} must be a finite number, got {v}")
            c = min(max(v, spec.min), spec.max)
            clamped |= abs(c - v) > DOMAIN_SLACK
            out[spec.name] = c
        return out, clamped

    def vector(self, params: Mapping[str, float]) -> np.ndarray:
        """Parameter vector in the library's order; missing names take the spec's typical value."""
        out = np.empty(len(self.parameters))
        for i, spec in enumerate(self.parameters):
            v = params.get(spec.name, spec.typical)
            try:
                out[i] = float(v)
            except (TypeError, ValueError):
                raise LibraryError(f"parameter {spec.name} must be a number, got {v!r}") from None
            if not math.isfinite(out[i]):
                raise LibraryError(f"parameter {spec.name} must be a finite number, got {v!r}")
        return out

    def weight_vector(self, params: Mapping[str, float], foot: str) -> np.ndarray:
        return self._interp(foot).weights(self.vector(params))

    def weights(self, params: Mapping[str, float], foot: str) -> list[tuple[str, float]]:
        """(example name, weight) for the foot's examples; weights sum to 1 and may be negative."""
        interp = self._interp(foot)
        w = interp.weights(self.vector(params))
        return [(e.name, float(x)) for e, x in zip(interp.examples, w)]

    def blend(self, params: Mapping[str, float], foot: str, *, exact: bool = False) -> StepBlend:
        """The blended step for `params` (not clamped: extrapolates beyond the examples)."""
        interp = self._interp(foot)
        p = self.vector(params)
        if exact:
            w = interp.weights(p)
            return exact_step(self.skeleton, interp.clips, interp.keytimes, w)
        return interp.fast.step(p)

    def step_keytimes(self, params: Sequence[Mapping[str, float]], foot: str) -> np.ndarray:
        """Keytimes (S, K) of the blended steps for several parameter sets, without blending any pose."""
        interp = self._interp(foot)
        return interp.weights(np.stack([self.vector(p) for p in params])) @ interp.keytimes

    def blend_steps(self, params: Sequence[Mapping[str, float]], foot: str) -> StepBlends:
        """The blended steps of `foot` for several parameter sets at once (the walk's fast path)."""
        return self._interp(foot).fast.steps(np.stack([self.vector(p) for p in params]))

    def content_hash(self) -> str:
        return self._hash

    def _interp(self, foot: str) -> FootInterpolator:
        try:
            return self._feet[foot]
        except KeyError:
            raise LibraryError(f"library {self.id!r} has no examples for foot {foot!r} "
                               f"(it has {sorted(self._feet)})") from None

    def _compute_hash(self) -> str:
        h = hashlib.sha256()
        head = {
            "format": FORMAT,
            "skeleton": self.skeleton.to_dict(),
            "parameters": [p.to_dict() for p in self.parameters],
            "rig": self.rig,
            "ankle_height": self.ankle_height,
            "settings": self.settings,
        }
        h.update(json.dumps(head, sort_keys=True).encode())
        for e in self.examples:
            h.update(json.dumps([e.name, e.foot, e.mirror_of, e.motion.fps]).encode())
            for arr in (e.params, e.keytimes, e.motion.root_positions, e.motion.rotations, e.motion.translations):
                if arr is not None:
                    h.update((np.ascontiguousarray(arr, dtype=np.float64) + 0.0).tobytes())  # + 0.0: -0.0 hashes as 0.0
        return h.hexdigest()

    # ------------------------------------------------------------------ files
    def save(self, folder: str | os.PathLike) -> Path:
        """`library.json` plus one BVH clip per own (not mirrored) example under `clips/`."""
        from .bvh import write_bvh

        folder = Path(folder)
        (folder / "clips").mkdir(parents=True, exist_ok=True)
        entries, taken = [], set()
        for e in self.examples:
            if e.mirror_of is not None:
                continue
            clip = f"clips/{_clip_stem(e.name, taken)}.bvh"
            write_bvh(e.motion, folder / clip, precision=SAVE_PRECISION)
            entries.append({
                "name": e.name, "foot": e.foot, "clip": clip,
                "params": {n: float(v) for n, v in zip(self.parameter_names, e.params)},
                "keytimes_s": [float(k) for k in e.keytimes],
            })
        doc = {
            "format": FORMAT,
            "id": self.id,
            "title": self.title,
            "fps": self.fps,
            "parameters": [p.to_dict() for p in self.parameters],
            "rig": self.rig,
            "ankle_height": self.ankle_height,
            "settings": self.settings,
            "examples": entries,
            "interpolation": self.interpolation,
        }
        (folder / LIBRARY_FILE).write_text(json.dumps(doc, indent=1))
        return folder

    @classmethod
    def load(cls, folder: str | os.PathLike, cache_dir: str | os.PathLike | None = None, *, error_measure="auto",
             library_id: str | None = None) -> Library:
        """Read a saved library; the interpolator comes from `cache_dir` when its content hash is there.

        `library_id` is the id it is served under (its folder's name, say), else the one stored in it.
        A custom (non-walking) error measure is not stored: pass it again, or the library is fitted
        without refinement when it is not in the cache.
        """
        from .bvh import BVHError, read_bvh

        folder = Path(folder)
        path = folder / LIBRARY_FILE
        try:
            text = _read_library_file(path)
        except FileNotFoundError:
            raise LibraryError(f"{folder} holds no {LIBRARY_FILE}") from None
        try:
            doc = json.loads(text.decode("utf-8"))
        except json.JSONDecodeError as e:
            raise LibraryError(f"{path}: not valid JSON ({e})") from None
        except UnicodeDecodeError as e:
            raise LibraryError(f"{path}: not UTF-8 text ({e.reason} at byte {e.start})") from None
        except ValueError:  # Python's limit on the digits of an integer
            raise LibraryError(f"{path}: a number in it has more than {sys.get_int_max_str_digits()} digits") from None
        except RecursionError:
            raise LibraryError(f"{path}: nested too deeply to be a library") from None
        if not isinstance(doc, dict) or doc.get("format", FORMAT) != FORMAT:
            found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
            raise LibraryError(f"{path}: not a library of format {FORMAT!r} (found {found!r})")
        if (problem := _document_problem(doc)) is not None:
            raise LibraryError(f"{path}: {problem}")
        try:
            parameters = [ParameterSpec(**p) for p in doc["parameters"]]
            names = [p.name for p in parameters]
            examples, skeleton = [], None
            for entry in doc["examples"]:
                clip = _clip_file(folder, entry["clip"], entry["name"])
                try:
                    motion = read_bvh(clip)
                except BVHError as e:  # ("12: truncated hierarchy" named neither the library nor the file)
                    where = f"{clip}:{e.line}" if e.line is not None else str(clip)
                    raise LibraryError(f"example {entry['name']}: {where}: {e.reason}") from None
                if skeleton is None:
                    skeleton = motion.skeleton
                missing = [n for n in names if n not in entry["params"]]
                if missing:
                    raise LibraryError(f"example {entry['name']} lacks parameters {missing}")
                examples.append(Example(entry["name"], entry["foot"], np.array([float(entry["params"][n]) for n in names]),
                                        np.asarray(entry["keytimes_s"], dtype=float), motion))
            settings = doc.get("settings") or {}  # null: none
        except (KeyError, TypeError) as e:
            raise LibraryError(f"{path}: missing or malformed field {e}") from None
        if not examples:
            raise LibraryError(f"{path}: no examples")
        stored_measure = settings.get("error_measure")
        measure, flat_foot = error_measure, None
        if stored_measure is not None and not isinstance(stored_measure, dict):
            raise LibraryError(f"{path}: settings.error_measure must be an object or null, got {type(stored_measure).__name__}")
        if error_measure == "auto":
            if stored_measure is None:
                measure = None
            elif stored_measure.get("kind") == "walking":
                measure = "auto"
                flat_foot = _stored_flat_foot(stored_measure.get("flat_foot"), path)
            else:
                measure = _StoredMeasure(stored_measure)  # only its description; fitted if the cache has it
        refine_settings = _refine_settings(settings["refine"]) if "refine" in settings else None
        rig = doc.get("rig") or {}
        if not isinstance(rig, dict):
            raise LibraryError(f"{path}: rig must be an object of role -> joint name, got {type(rig).__name__}")
        return cls.build(
            library_id or doc.get("id", folder.name), doc.get("title", ""), skeleton, examples, parameters, rig,
            fps=doc.get("fps"), ankle_height=doc.get("ankle_height"), mirror=settings.get("mirror"),
            samples_per_interval=_stored_samples(settings.get("samples_per_interval")), refine_settings=refine_settings,
            error_measure=measure, flat_foot=flat_foot, cache_dir=cache_dir,
        )


# ---------------------------------------------------------------------------------------------- helpers


def _document_problem(doc: dict) -> str | None:
    """What is wrong with the shape of a library.json (None when nothing): each field of the right kind, named
    by its path (`parameters[0].min`), before anything is built from it."""
    def kind(v) -> str:
        return repr(v) if isinstance(v, (int, float, str, bool)) or v is None else type(v).__name__

    parameters, examples = doc.get("parameters"), doc.get("examples")
    if not isinstance(parameters, list) or not parameters:
        return f"parameters must be a non-empty list, got {'an empty list' if parameters == [] else kind(parameters)}"
    for i, p in enumerate(parameters):
        if not isinstance(p, dict):
            return f"parameters[{i}] must be an object, got {kind(p)}"
        if set(p) != {"name", "unit", "min", "max", "typical"}:
            return f"parameters[{i}] must have exactly name, unit, min, max and typical, got {sorted(map(str, p))}"
        for key in ("name", "unit"):
            if not isinstance(p[key], str):
                return f"parameters[{i}].{key} must be a string, got {kind(p[key])}"
        for key in ("min", "max", "typical"):
            if not (is_real(p[key]) and abs(p[key]) <= MAX_PARAMETER_MAGNITUDE):
                return f"parameters[{i}].{key} must be a finite number within ±{MAX_PARAMETER_MAGNITUDE:g}, got {kind(p[key])}"
    if not isinstance(examples, list) or not examples:
        return f"examples must be a non-empty list, got {'an empty list' if examples == [] else kind(examples)}"
    names = [p["name"] for p in parameters]
    for i, e in enumerate(examples):
        if not isinstance(e, dict):
            return f"examples[{i}] must be an object, got {kind(e)}"
        for key in ("name", "foot", "clip"):
            if not isinstance(e.get(key), str) or not e[key] or "\0" in e[key]:
                what = "a file name inside the library folder" if key == "clip" else "a non-empty string"
                return f"examples[{i}].{key} must be {what}, got {kind(e.get(key))}"
        params = e.get("params")
        if not isinstance(params, dict):
            return f"examples[{i}].params must be an object of parameter name -> number, got {kind(params)}"
        for name in names:  # the library's parameters (other keys are notes, and are left alone)
            if name in params and not (is_real(params[name]) and abs(params[name]) <= MAX_PARAMETER_MAGNITUDE):
                return f"examples[{i}].params.{name} must be a finite number within ±{MAX_PARAMETER_MAGNITUDE:g}, got {kind(params[name])}"
        keys = e.get("keytimes_s")
        if not isinstance(keys, list):
            return f"examples[{i}].keytimes_s must be a list of finite numbers (seconds), got {kind(keys)}"
        for k, key in enumerate(keys):
            if not is_real(key):
                return f"examples[{i}].keytimes_s[{k}] must be a finite number (seconds), got {kind(key)}"
    for key, wanted in (("settings", dict), ("rig", dict), ("title", str), ("id", str)):
        if doc.get(key) is not None and not isinstance(doc[key], wanted):
            return f"{key} must be {'an object' if wanted is dict else 'a string'}, got {kind(doc[key])}"
    for key in ("fps", "ankle_height"):
        if doc.get(key) is not None and not is_real(doc[key]):
            return f"{key} must be a finite number or null, got {kind(doc[key])}"
    mirror = (doc.get("settings") or {}).get("mirror")
    if mirror is not None and not isinstance(mirror, bool):
        return f"settings.mirror must be true, false or null, got {kind(mirror)}"
    return None


class _StoredMeasure:
    """Stands for a custom measure known only by its description: it keeps the content hash stable."""

    keytime_indices = ()

    def __init__(self, description: dict):
        self.description = description

    def describe(self) -> dict:
        return self.description

    def __call__(self, *args):
        raise LibraryError(f"error measure {self.description} is not available here; pass error_measure=")


def _describe(measure) -> dict:
    if hasattr(measure, "describe"):
        return measure.describe()
    return {"kind": type(measure).__qualname__}


def _resolve_measure(error_measure, rig: Mapping[str, str], ankle_height: float | None, flat_foot: FlatFoot | None = None):
    if isinstance(error_measure, str):
        if error_measure != "auto":
            raise LibraryError(f"error_measure must be 'auto', None or a measure object, got {error_measure!r}")
        roles = [f"{f}_{r}" for f in FEET for r in ("ankle", "toe")]
        if ankle_height is not None and all(r in rig for r in roles):
            return WalkingStepMeasure(rig, ankle_height, flat_foot)
        return None
    return error_measure


def _stored_flat_foot(stored, path) -> FlatFoot | None:
    """The walking measure's flat foot from library.json (absent: none), checked."""
    if stored is None:
        return None
    try:
        pitch, heel = float(stored["toe_pitch"]), float(stored["heel_behind_m"])
    except (KeyError, TypeError, ValueError):
        raise LibraryError(f"{path}: settings.error_measure.flat_foot needs numbers toe_pitch and heel_behind_m") from None
    if not (np.isfinite(pitch) and abs(pitch) < np.pi / 2 and np.isfinite(heel) and 0.0 <= heel <= 1.0):
        raise LibraryError(f"{path}: settings.error_measure.flat_foot: toe_pitch within ±π/2 rad and heel_behind_m "
                           f"from 0 to 1 m, got {stored!r}")
    return FlatFoot(pitch, heel)


def _validate(skeleton: Skeleton, examples: list[Example], parameters: list[ParameterSpec]) -> None:
    if not examples:
        raise LibraryError("a library needs at least one example")
    if not parameters:
        raise LibraryError("a library needs at least one parameter")
    seen = set()
    d = len(parameters)
    for e in examples:
        if e.name in seen:
            raise LibraryError(f"two examples are named {e.name!r}")
        seen.add(e.name)
        if e.foot not in FEET:
            raise LibraryError(f"example {e.name}: foot must be 'left' or 'right', got {e.foot!r}")
        e.params = np.asarray(e.params, dtype=float).reshape(-1)
        if e.params.shape != (d,) or not np.all(np.isfinite(e.params)):
            raise LibraryError(f"example {e.name}: params must be {d} finite numbers, got {e.params.tolist()}")
        if e.motion.skeleton.names != skeleton.names:
            raise LibraryError(f"example {e.name}: its skeleton's joints differ from the library's")
        e.keytimes = validate_keytimes(e.keytimes, e.motion.duration, name=f"keytimes of {e.name}")
        # (a saved library whose steps last milliseconds walked 5 footsteps in 2 frames, its joints at 7,000 deg/s)
        if e.keytimes[-1] - e.keytimes[0] < MIN_STEP_S:
            raise LibraryError(f"example {e.name}: its step lasts {e.keytimes[-1] - e.keytimes[0]:.3g} s from its first "
                               f"keytime to its last; a step takes at least {MIN_STEP_S:g} s")
        brief = np.flatnonzero(np.diff(e.keytimes) * e.motion.fps < 1.0 - 1e-6)
        if brief.size:
            i = int(brief[0])
            raise LibraryError(f"example {e.name}: K{i} to K{i + 1} is {e.keytimes[i + 1] - e.keytimes[i]:.3g} s, less "
                               f"than a frame of its clip (1/{e.motion.fps:g} s)")
    stack_keytimes([e.keytimes for e in examples], [e.name for e in examples])
    for spec in parameters:
        if not spec.min <= spec.typical <= spec.max:
            raise LibraryError(f"parameter {spec.name}: need min <= typical <= max, got {spec.min}, {spec.typical}, {spec.max}")


def _with_mirrors(examples: list[Example], mirror: bool | None) -> list[Example]:
    if mirror is False:
        return list(examples)
    present = {e.foot for e in examples}
    jm = mirror_joint_map(examples[0].motion.skeleton.names)
    out = list(examples)
    for e in examples:
        other = "right" if e.foot == "left" else "left"
        if mirror is True or other not in present:
            out.append(mirror_example(e, jm))
    return out


def _mirrors_of(examples: list[Example], others: list[Example]) -> bool:
    """True when `examples` are exactly the mirror images of `others`, in order."""
    return len(examples) == len(others) and all(
        e.mirror_of == o.name and np.array_equal(e.params, o.params) for e, o in zip(examples, others)
    )


def _fit_foot(lib: Library, foot: str, examples: list[Example], grid: GenericGrid, measure, settings: RefineSettings,
              names: list[str]) -> FootInterpolator:
    points = np.stack([e.params for e in examples])
    ex_names = [e.name for e in examples]
    if measure is None or isinstance(measure, _StoredMeasure):
        if isinstance(measure, _StoredMeasure):
            warnings.warn(f"library {lib.id}: error measure {measure.description} not available, fitted without refinement")
        weights = CardinalWeights.fit(points, names=ex_names, dimension_names=names)
        report = {"refined": False, "pseudo_example_count": 0, "max_error_before": None, "max_error_after": None,
                  "mean_error_before": None, "mean_error_after": None}
        return FootInterpolator(foot, examples, weights, grid, np.zeros((0, points.shape[1])),
                                np.zeros((0, len(examples))), report)
    lo = np.array([p.min for p in lib.parameters])
    hi = np.array([p.max for p in lib.parameters])
    result = refine(points, _realised_function(grid, measure, foot, names), lo, hi, settings,
                    names=ex_names, dimension_names=names)
    report = {"refined": True, **result.report, "parameters": names}
    return FootInterpolator(foot, examples, result.weights, grid, result.pseudo_points, result.pseudo_weights, report)


def _summarise(feet: Mapping[str, FootInterpolator]) -> dict:
    """Library-wide figures (max over feet, mean of the feet's means) plus each foot's report."""
    reports = {f: i.report for f, i in feet.items()}
    out: dict = {"pseudo_example_count": sum(i.pseudo_points.shape[0] for i in feet.values()),
                 "algorithm_version": ALGORITHM_VERSION}
    for key, how in (("max_error_before", max), ("max_error_after", max),
                     ("mean_error_before", np.mean), ("mean_error_after", np.mean)):
        vals = [r.get(key) for r in reports.values() if r.get(key) is not None]
        out[key] = float(how(vals)) if vals else None
    out["error_unit"] = next((r["error_unit"] for r in reports.values() if "error_unit" in r), None)
    out["feet"] = reports
    return out


def _as_saved(example: Example) -> Example:
    """The example with its motion as `save` writes and `load` reads it (a BVH round trip at save precision)."""
    from .bvh import parse_bvh, write_bvh

    return dataclasses.replace(example, motion=parse_bvh(write_bvh(example.motion, precision=SAVE_PRECISION)))


def _cache_path(cache_dir, content_hash: str) -> Path:
    return Path(cache_dir) / f"interp-{content_hash[:40]}-v{ALGORITHM_VERSION}.npz"


def discard_cache(cache_dir, content_hash: str) -> None:
    """Delete the interpolator cached for `content_hash` (a deleted library's): the cache must not outgrow
    the libraries it serves."""
    try:
        _cache_path(cache_dir, content_hash).unlink()
    except OSError:
        pass  # gone already, or a cache that cannot be written: it stays, keyed by content, and is served to no other


def _read_cache(cache_dir, content_hash: str):
    if cache_dir is None:
        return None
    path = _cache_path(cache_dir, content_hash)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except Exception as e:  # noqa: BLE001 (a damaged cache file, however it fails to read, is refitted, not fatal:
        # a cut-short one was a BadZipFile, an empty one an EOFError, a flipped byte a CRC error)
        warnings.warn(f"ignoring unreadable interpolator cache {path}: {type(e).__name__}: {e}")
        return None


def _cached_interpolator(cached: dict, foot: str, examples: list[Example], grid: GenericGrid,
                         dims: int) -> FootInterpolator | None:
    """The `foot`'s interpolator from a cache's arrays, or None where they are missing or do not fit its
    examples (another version's file, a damaged one)."""
    prefix, n = f"{foot}/", len(examples)
    weights = CardinalWeights.from_arrays(cached, prefix, n, dims)
    try:
        points, point_weights = np.asarray(cached[prefix + "pseudo_points"]), np.asarray(cached[prefix + "pseudo_weights"])
        report = json.loads(str(cached[prefix + "report"]))
    except (KeyError, ValueError):
        return None
    if (weights is None or points.ndim != 2 or points.shape[1] != dims or point_weights.shape != (points.shape[0], n)
            or not isinstance(report, dict)):
        return None
    return FootInterpolator(foot, examples, weights, grid, points, point_weights, report)


def _write_cache(cache_dir, content_hash: str, interps) -> None:
    if cache_dir is None:
        return
    arrays = {}
    for interp in interps:
        arrays.update(interp.to_arrays())
    path = _cache_path(cache_dir, content_hash)
    try:
        save_npz(path, **arrays)
    except OSError as e:  # a cache only speeds the next load up: a read-only or full one is no reason to fail
        warnings.warn(f"the interpolator cache {path} was not written ({e.strerror or e}): the library works, and "
                      f"is fitted again when it next loads")


MAX_PARAMETER_MAGNITUDE = 1e6  # a step parameter (metres, degrees) beyond this is no step: ranges must stay computable
# (the default library: 81) the fit solves a system of their number, the grid holds each: a saved library at this cap
# takes about 36 s to load and fit on one core, two thirds of it the grid's resampling, whatever its refinement settings
MAX_EXAMPLES_PER_FOOT = 1000
MAX_CLIP_BYTES = 64_000_000  # a saved example's clip larger than this is refused


MAX_LIBRARY_FILE_BYTES = 16_000_000  # a library.json larger than this is refused (MAX_EXAMPLES_PER_FOOT's take ~1 MB)


def _read_library_file(path: Path) -> bytes:
    """The bytes of a library.json: a regular file of at most MAX_LIBRARY_FILE_BYTES. Opened without blocking and
    checked before it is read: a FIFO there held the server's start for ever, and /dev/zero filled its memory."""
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise
    except OSError as error:  # a link loop, say
        raise LibraryError(f"{path}: {error.strerror or error}") from None
    if not stat.S_ISREG(info.st_mode):  # (opening some devices fails, or waits, before it can be checked)
        raise LibraryError(f"{path}: not a regular file")
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise LibraryError(f"{path}: not a regular file")
        with os.fdopen(os.dup(fd), "rb") as f:
            data = f.read(MAX_LIBRARY_FILE_BYTES + 1)
    finally:
        os.close(fd)
    if len(data) > MAX_LIBRARY_FILE_BYTES:
        raise LibraryError(f"{path}: larger than {MAX_LIBRARY_FILE_BYTES} bytes")
    return data


def _clip_file(folder: Path, clip, name) -> Path:
    """The clip of example `name`: a regular file inside the library folder (no path out of it, no device)."""
    if not isinstance(clip, str) or not clip:
        raise LibraryError(f"example {name}: clip must be a file name inside the library folder")
    root = folder.resolve()
    path = (folder / clip).resolve()
    if root not in path.parents:
        raise LibraryError(f"example {name}: clip {clip!r} lies outside the library folder")
    try:
        info = path.stat()
    except OSError:
        raise LibraryError(f"example {name}: clip {clip!r} is missing") from None
    if not stat.S_ISREG(info.st_mode):
        raise LibraryError(f"example {name}: clip {clip!r} is not a regular file")
    if info.st_size > MAX_CLIP_BYTES:
        raise LibraryError(f"example {name}: clip {clip!r} is larger than {MAX_CLIP_BYTES} bytes")
    return path


# Stored refinement settings at these limits fit in seconds (162 examples of one parameter: 6.6 s, 3.6 with the
# defaults; at the previous limits, 1000 rounds of 4096 candidates a dimension with 100 Newton steps, one upload
# kept a core busy for 7 minutes); the defaults are
# 40 rounds, 128 candidates, 6 Newton steps, batches of 16.
REFINE_LIMITS = {"max_rounds": 200, "candidates_per_dimension": 512, "newton_iterations": 20, "batch": 64,
                 "patience": 50, "max_pseudo_examples": 2000}


MAX_SAMPLES_PER_INTERVAL = 4096  # generic-time grid samples between two keytimes a saved library may ask for


def _stored_samples(value) -> list[int] | None:
    """A saved library's grid samples per keytime interval (None: chosen where the motion bends), within bounds:
    the grid is held in memory and cached on disk, so a library must not ask for an endless one."""
    if value is None:
        return None
    values = value if isinstance(value, list) else [value]
    if not values or not all(isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= MAX_SAMPLES_PER_INTERVAL
                             for v in values):
        raise LibraryError(f"settings.samples_per_interval must be null, or a whole number (or a list of them, one per "
                           f"keytime interval) within 1..{MAX_SAMPLES_PER_INTERVAL}, got {quoted(value)}")
    return values


def _refine_settings(values) -> RefineSettings:
    """Stored refinement settings, within bounds (a saved library must not ask for endless fitting)."""
    if not isinstance(values, dict):
        raise LibraryError("settings.refine must be an object")
    try:
        settings = RefineSettings(**values)
    except TypeError as e:
        raise LibraryError(f"settings.refine: {e}") from None
    for key, limit in REFINE_LIMITS.items():  # counts (only the pseudo-example cap may be null: as many as examples)
        v = getattr(settings, key)
        if (v is not None or key != "max_pseudo_examples") and not (
                isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= limit):
            nullable = "null or " if key == "max_pseudo_examples" else ""
            raise LibraryError(f"settings.refine.{key} must be {nullable}a whole number within 0..{limit}, got {quoted(v)}")
    for key in ("tolerance", "min_separation"):
        v = getattr(settings, key)
        if not (is_real(v) and v >= 0):
            raise LibraryError(f"settings.refine.{key} must be a finite number >= 0, got {quoted(v)}")
    return settings


def _validate_settings(skeleton: Skeleton, rig: Mapping[str, str], fps, ankle_height: float | None) -> None:
    """The rig names joints of the skeleton; fps and ankle height, when given, are sane positive numbers."""
    for role, joint in rig.items():
        if not isinstance(joint, str) or joint not in skeleton.names:
            raise LibraryError(f"rig role {role!r} names joint {joint!r}, which the skeleton lacks")
    for foot in FEET:  # a leg is named whole or not at all (a library without legs interpolates, but cannot walk)
        roles = [f"{foot}_{part}" for part in ("hip", "knee", "ankle", "toe")]
        named = [r for r in roles if r in rig]
        if named and len(named) < len(roles):
            raise LibraryError(f"rig names {', '.join(named)} but not {', '.join(r for r in roles if r not in rig)}: "
                               f"a leg needs all four roles, or none")
        if named:
            hip, knee, ankle = (skeleton.index(rig[r]) for r in roles[:3])
            if skeleton.chain(ankle)[-3:] != [hip, knee, ankle]:  # as the leg IK needs it (footlock.make_legs)
                raise LibraryError(f"rig: {foot}_ankle {rig[roles[2]]!r} must be the child of {foot}_knee {rig[roles[1]]!r}, "
                                   f"and that of {foot}_hip {rig[roles[0]]!r}")
    if fps is not None and not (is_real(fps) and 1 <= fps <= 10_000):
        raise LibraryError(f"fps must be a number of frames per second from 1 to 10000, got {fps!r}")
    if ankle_height is not None and not (np.isfinite(ankle_height) and 0 < ankle_height < 10.0):
        raise LibraryError(f"ankle_height must be a positive height in metres below 10, got {ankle_height!r}")


def _clip_stem(name: str, taken: set[str]) -> str:
    """A file name for an example's clip: its name made safe, shortened and made unique by a hash of the
    name where needed (names that differ only in unsafe characters or case must not share a file)."""
    stem = re.sub(r"^\.|[^A-Za-z0-9_.-]+", "_", name) or "clip"  # (no hidden file: an upload may not hold one)
    if len(stem) > 100 or stem.lower() in taken:
        stem = f"{stem[:100]}-{hashlib.sha256(name.encode()).hexdigest()[:12]}"
    taken.add(stem.lower())
    return stem
