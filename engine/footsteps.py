"""Walk input: footsteps parsed and checked, and each step measured against a library's reach; every error
names its footstep and field."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from .gait import FEET, STEP_PARAMETERS, step_parameters
from .library import DOMAIN_SLACK
from .limits import MAX_FOOTSTEPS, MIN_FOOTSTEPS
from .terrain import MAX_ABS_M, Terrain, TerrainError
from .text import against, quoted
from .values import is_real

# - Footstep `position` is [x, y, z]; y may be null: the terrain's height there, 0 without a terrain.
# - Impossible steps (errors): beyond the library's domain by more than its width, rising or falling more than
#   MAX_STEP_RISE_M, footprints farther apart than MAX_STEP_SPAN_M (`hard_limits`), or over ground higher than
#   MAX_OBSTACLE_M (`obstacle_errors`); steps outside the domain but within reach are clamped to it (an error only
#   for a strict walk).

FPS_RANGE = (1.0, 1000.0)
ON_GROUND_M = 0.01  # a footprint this close to the terrain's height stands on the terrain (and its slope)
# A footprint given below the ground under its heel and at its ankle by more than this is refused: the foot would
# stand in the ground, and the swing foot, kept over it, climbs out of a hole at every step (0.55 m down, a joint
# turned at 2,000 deg/s; 0.2 m, 973-977; 0.05 m, 505 as on the level). Soft ground and a heightfield's rounding stay
# within it, and so do toes reaching into a riser ahead (its ramp, between a coarse heightfield's samples). Taken at
# the lowest point under the whole sole, a foot sunk 0.3 m into a block with its toe tip off it was let through.
MAX_BELOW_GROUND_M = 0.05
MAX_ABS_YAW_DEG = 1e6  # a heading beyond this many degrees is refused (from about 1e16 a float skips whole degrees)
# Steps nobody can take (beyond the domain by more than its width, e.g. ~2x the longest step), used
# when the library does not vary a parameter: forward, lateral (outward), rise, turn (outward).
FALLBACK_HARD_LIMITS = {"forward_m": (-0.6, 1.8), "lateral_m": (-0.3, 0.8), "rise_m": (-0.5, 0.5), "turn_deg": (-90, 90)}
# A step rises or falls at most this far (or as far as its library's own domain goes): the domain widened by its
# width gave the built-in library +-0.9 m, and stepping 0.55 m down a joint turned at 2,900-4,200 deg/s, 0.6 m down
# at 4,600-6,200, 0.9 m down the footprints were missed by 67 mm (0.5 m down: 1,100-1,250 deg/s; 0.5 m up: 760-830,
# the standing leg stretched to reach).
MAX_STEP_RISE_M = 0.5
# Footprints a step goes between (the stance foot's and the landing foot's) lie at most this far apart, across the
# ground, or as far as the library's own domain reaches: the built-in library took steps up to 1.8 m, and from 1.4 m
# its legs could not reach them (from 1.6 m the footprints were missed by 2-10 cm).
MAX_STEP_SPAN_M = 1.35
# The ground a swing foot passes over (within SWEPT_HALF_WIDTH_M of the line between the footprints it leaves and
# lands on) rises at most this far above both: over 0.6 m a joint turned at 1,200-1,600 deg/s, over 0.7 m at 2,300-5,400
# (the leg cannot lift the foot over it), over 1 m at 5,700-5,900, and through a 3 m wall the foot went 1.4 m deep.
MAX_OBSTACLE_M = 0.6
SWEPT_HALF_WIDTH_M = 0.05
LIMIT_SLACK = 1e-9  # a step exactly at a hard limit, measured from positions with rounding, is still allowed
PARAMETER_FIELD = {"forward_m": "position", "lateral_m": "position", "rise_m": "position", "turn_deg": "yaw_deg"}


class WalkError(ValueError):
    """Invalid walk input; `.errors` lists every problem as {"footstep": i | None, "field", "message"}."""

    def __init__(self, errors: Sequence[Mapping]):
        self.errors = [dict(e) for e in errors]
        super().__init__("; ".join(_describe_error(e) for e in self.errors) or "invalid walk")


def _describe_error(e: Mapping) -> str:
    where = f"footsteps[{e['footstep']}].{e['field']}" if e.get("footstep") is not None else e["field"]
    return f"{where}: {e['message']}"


def input_error(index, field_name, message) -> dict:
    """One problem of a walk's input, as WalkError lists them."""
    return {"footstep": index, "field": field_name, "message": message}


@dataclass(frozen=True)
class Footstep:
    """A validated footprint: index in the walk, foot, ground point (3,), heading (radians) and the slope of
    the plane the foot stands on (level without a terrain, or where the ground under the sole is no plane)."""

    index: int
    foot: str
    position: np.ndarray
    yaw: float
    slope: np.ndarray = field(default_factory=lambda: np.zeros(2))  # (dy/dx, dy/dz) of the ground it stands on

    def to_dict(self) -> dict:
        return {"foot": self.foot, "position": [float(v) for v in self.position], "yaw_deg": float(np.degrees(self.yaw))}


def _field(raw, name, default=None):
    if isinstance(raw, Mapping):
        return raw.get(name, default)
    return getattr(raw, name, default)


def parse_footstep(raw, index: int, terrain: Terrain | None = None) -> Footstep:
    """One footstep {"foot", "position": [x, y, z], "yaw_deg"}; y may be null: the terrain's height there
    (0 without a terrain). Raises WalkError listing every bad field of this footstep."""
    errors = []
    if not isinstance(raw, Mapping) and not hasattr(raw, "foot"):
        raise WalkError([input_error(index, "footstep", "must be an object with foot, position and yaw_deg")])
    foot = _field(raw, "foot")
    if foot not in FEET:
        errors.append(input_error(index, "foot", f"must be 'left' or 'right', got {quoted(foot)}"))
    pos = _field(raw, "position")
    xyz = None
    if not isinstance(pos, (list, tuple, np.ndarray)) or len(pos) != 3:
        errors.append(input_error(index, "position", "must be [x, y, z] (y may be null to take the terrain height)"))
    else:
        bad = [k for k, v in enumerate(pos) if not (k == 1 and v is None) and not is_real(v)]
        far = [k for k, v in enumerate(pos) if k not in bad and v is not None and abs(v) > MAX_ABS_M]
        if bad:
            errors.append(input_error(index, "position", f"component(s) {bad} must be finite numbers, got {quoted(list(pos))}"))
        elif far:
            errors.append(input_error(index, "position", f"component(s) {far} lie beyond ±{MAX_ABS_M:g} m, got {list(pos)}"))
        else:
            ground = float(terrain.height(pos[0], pos[2])) if terrain is not None else 0.0
            filled = pos[1] is None
            xyz = np.array([float(pos[0]), ground if filled else float(pos[1]), float(pos[2])])
    yaw = _field(raw, "yaw_deg", None)
    if not is_real(yaw):
        errors.append(input_error(index, "yaw_deg", f"must be a finite number of degrees, got {quoted(yaw)}"))
    elif abs(yaw) > MAX_ABS_YAW_DEG:  # (1e300 is no heading: the next footstep was blamed, as a step back from it)
        errors.append(input_error(index, "yaw_deg", f"lies beyond ±{MAX_ABS_YAW_DEG:g} degrees, got {yaw:g}"))
    if errors:
        raise WalkError(errors)
    heading = float(np.radians(yaw))
    if terrain is not None and not filled:
        under = terrain.heel_ground(xyz[0], xyz[2], heading)
        if xyz[1] < under - MAX_BELOW_GROUND_M - LIMIT_SLACK:
            raise WalkError([input_error(index, "position", (
                f"y = {xyz[1]:.3g} lies {under - xyz[1]:.3g} m below the ground under the foot (the terrain is "
                f"{under:.3g} m high there, under its heel and ankle); a footprint stands at most "
                f"{MAX_BELOW_GROUND_M:g} m in the ground (give y null to stand on the terrain)"))])
    slope = np.zeros(2)
    if terrain is not None and abs(xyz[1] - ground) <= ON_GROUND_M:
        slope, above = terrain.support(xyz[0], xyz[2], heading)
        if filled:  # the height the terrain gives is where the sole rests (over a hollow: its heel and toe)
            xyz[1] += above
    return Footstep(index, foot, xyz, heading, slope)


def check_sequence(footsteps: Sequence[Footstep]) -> list[dict]:
    """Errors of the sequence as a whole: alternation of feet (counts are checked by the caller)."""
    return [
        input_error(b.index, "foot", f"feet must alternate: footsteps {a.index} and {b.index} are both {b.foot}")
        for a, b in zip(footsteps[:-1], footsteps[1:])
        if a.foot == b.foot
    ]


@dataclass
class StepPlan:
    """What step i (landing footstep i from stance footstep i-1) asks of the library."""

    footstep: int
    foot: str  # the swing foot, landing on footstep `footstep`
    requested: dict  # all four measured parameters
    params: dict  # the library's parameters, clamped to its domain
    clamped: bool


def hard_limits(library) -> dict[str, tuple[float, float]]:
    """Per parameter, the range beyond which a step is impossible: the domain widened by its width
    (and by at least its own magnitude), e.g. forward 0.3-0.9 m -> -0.3-1.8 m; a rise at most MAX_STEP_RISE_M.
    And "span_m": how far apart its footprints may lie (step_span_limit)."""
    out = dict(FALLBACK_HARD_LIMITS, span_m=(0.0, step_span_limit(library)))
    for spec in library.parameters:
        width = spec.max - spec.min
        lo, hi = spec.min - max(width, abs(spec.min)), spec.max + max(width, abs(spec.max))
        if spec.name == "rise_m":
            cap = max(MAX_STEP_RISE_M, abs(spec.min), abs(spec.max))
            lo, hi = max(lo, -cap), min(hi, cap)
        out[spec.name] = (lo, hi)
    return out


def step_span_limit(library) -> float:
    """How far apart (m, across the ground) a step's two footprints may lie: MAX_STEP_SPAN_M, or the farthest
    its library's domain reaches (forward and sideways at once)."""
    domain = {spec.name: max(abs(spec.min), abs(spec.max)) for spec in library.parameters}
    return max(MAX_STEP_SPAN_M, float(np.hypot(domain.get("forward_m", 0.0), domain.get("lateral_m", 0.0))))


def beyond_reach(limits: Mapping[str, tuple[float, float]], values: Mapping[str, float]) -> list[tuple[str, float, float, float]]:
    """(name, value, lo, hi) of the `values` outside their hard `limits` (rounding at a limit allowed)."""
    return [(name, values[name], lo, hi) for name, (lo, hi) in limits.items()
            if name in values and not lo - LIMIT_SLACK <= values[name] <= hi + LIMIT_SLACK]


def plan_step(library, stance: Footstep, landing: Footstep, limits=None, values=None) -> tuple[StepPlan, list[dict]]:
    """Parameters of the step stance -> landing (engine.gait.step_parameters, or `values` when measured
    already), clamped by the library; errors for parameters no human could reach."""
    if values is None:
        values = step_parameters(stance.position, stance.yaw, landing.position, landing.yaw, landing.foot)
    requested = {name: float(v) for name, v in zip(STEP_PARAMETERS, values)}
    errors = []
    limits = limits or hard_limits(library)
    for name, v, lo, hi in beyond_reach(limits, requested):
        unit = "°" if name.endswith("_deg") else " m"
        errors.append(input_error(landing.index, PARAMETER_FIELD.get(name, "position"),
                             f"impossible step from footstep {stance.index}: {name} = {against(v, lo, hi)}{unit}, "
                             f"a step can span {lo:.3g} to {hi:.3g}{unit}"))
    span, most = float(np.hypot(*(landing.position - stance.position)[[0, 2]])), limits["span_m"][1]
    if not errors and span > most + LIMIT_SLACK:
        errors.append(input_error(landing.index, "position", f"impossible step from footstep {stance.index}: the "
                                  f"footprints lie {against(span, most)} m apart, a step spans at most {most:.3g} m"))
    known = {spec.name for spec in library.parameters}
    params, clamped = library.clamp({k: v for k, v in requested.items() if k in known})
    return StepPlan(landing.index, landing.foot, requested, params, bool(clamped)), errors


def obstacle_errors(terrain: Terrain, flights: Sequence[tuple[Footstep, Footstep]]) -> list[dict]:
    """Errors of swing feet (from one footprint to the next of the same foot, or for a walk's first step from
    its first footprint) whose way the ground blocks: higher than MAX_OBSTACLE_M above both footprints."""
    errors = []
    for start, landing in flights:
        over = terrain.highest_between(start.position[[0, 2]], landing.position[[0, 2]], SWEPT_HALF_WIDTH_M) \
            - max(start.position[1], landing.position[1])
        if over > MAX_OBSTACLE_M:
            errors.append(input_error(landing.index, "position",
                                      f"impossible step from footstep {start.index}: the ground between them rises "
                                      f"{over:.2f} m above both, a step clears at most {MAX_OBSTACLE_M:g} m"))
    return errors


def _pair_parameters(pairs: Sequence[tuple[Footstep, Footstep]]) -> np.ndarray:
    """step_parameters (P, 4) of (stance, landing) pairs, measured together per landing foot."""
    out = np.empty((len(pairs), len(STEP_PARAMETERS)))
    for foot in FEET:
        mine = [k for k, (_, b) in enumerate(pairs) if b.foot == foot]
        if mine:
            stance, landing = zip(*(pairs[k] for k in mine))
            out[mine] = step_parameters(np.array([f.position for f in stance]), np.array([f.yaw for f in stance]),
                                        np.array([f.position for f in landing]), np.array([f.yaw for f in landing]), foot)
    return out


def clamp_error(library, plan: StepPlan) -> dict:
    parts = []
    for spec in library.parameters:
        v = plan.requested.get(spec.name, spec.typical)
        if not spec.min - DOMAIN_SLACK <= v <= spec.max + DOMAIN_SLACK:
            parts.append(f"{spec.name} = {against(v, spec.min, spec.max)} outside [{spec.min:g}, {spec.max:g}]")
    return input_error(plan.footstep, "position", "step outside the library's domain (strict): " + ", ".join(parts))


def walk_settings(fps, terrain) -> tuple[Terrain | None, list[dict]]:
    """A walk's terrain (a Terrain, or None) from its spec, and the errors of the spec and of `fps`."""
    errors = []
    try:
        terrain = Terrain.from_spec(terrain)
    except TerrainError as e:
        errors.append(input_error(None, f"terrain.{e.field}", e.message))
        terrain = None
    if not (is_real(fps) and FPS_RANGE[0] <= fps <= FPS_RANGE[1]):
        errors.append(input_error(None, "fps", f"must be a number from {FPS_RANGE[0]:g} to {FPS_RANGE[1]:g}, got {quoted(fps)}"))
    return terrain, errors


def validate_walk(library, footsteps, *, fps=60.0, strict=False, terrain=None):
    """Every input problem at once -> WalkError; else (footsteps, step plans, terrain)."""
    terrain, errors = walk_settings(fps, terrain)
    if isinstance(footsteps, (str, bytes, Mapping)) or not isinstance(footsteps, Iterable):
        raise WalkError(errors + [input_error(None, "footsteps", "must be a list of footsteps")])
    raw = list(footsteps)
    if not MIN_FOOTSTEPS <= len(raw) <= MAX_FOOTSTEPS:
        errors.append(input_error(None, "footsteps", f"{len(raw)} footsteps; a walk needs {MIN_FOOTSTEPS} to {MAX_FOOTSTEPS}"))
        if len(raw) > MAX_FOOTSTEPS:
            raise WalkError(errors)
    parsed = []
    for i, r in enumerate(raw):
        try:
            parsed.append(parse_footstep(r, i, terrain))
        except WalkError as e:
            errors.extend(e.errors)
    plans = []
    if len(parsed) == len(raw):
        errors.extend(check_sequence(parsed))
        limits = hard_limits(library)
        pairs = [(a, b) for a, b in zip(parsed[:-1], parsed[1:]) if a.foot != b.foot]
        for (a, b), values in zip(pairs, _pair_parameters(pairs)):
            plan, errs = plan_step(library, a, b, limits, values)
            errors.extend(errs)
            if strict and plan.clamped:
                errors.append(clamp_error(library, plan))
            plans.append(plan)
        if terrain is not None:
            errors.extend(obstacle_errors(terrain, [(parsed[max(i - 2, 0)], parsed[i]) for i in range(1, len(parsed))]))
    if errors:
        raise WalkError(errors)
    return parsed, plans, terrain
