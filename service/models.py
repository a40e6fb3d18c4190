"""Pydantic models of the HTTP contract: validated request bodies, and response schemas for OpenAPI only."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from engine.terrain import MAX_ABS_M, MIN_CELL_M
from service.settings import FPS_MAX, FPS_MIN

Finite = Annotated[float, Field(allow_inf_nan=False)]
Coordinate = Annotated[float, Field(ge=-MAX_ABS_M, le=MAX_ABS_M, allow_inf_nan=False)]  # metres
Foot = Literal["left", "right"]
Format = Literal["json", "bvh", "ndjson"]
# A schema-level ceiling; the configured STOPY_MAX_FOOTSTEPS is checked per request.
FOOTSTEPS_CEILING = 10_000
TERRAIN_SIDE_CEILING = 4096
# Parameter values: names are checked against the library per request.
Params = Annotated[dict[Annotated[str, Field(max_length=64)], Finite], Field(max_length=32)]

STRAIGHT_WALK = [
    {"foot": "left", "position": [0.1, 0.0, 0.0], "yaw_deg": 0.0},
    {"foot": "right", "position": [-0.1, 0.0, 0.7], "yaw_deg": 0.0},
    {"foot": "left", "position": [0.1, 0.0, 1.4], "yaw_deg": 0.0},
    {"foot": "right", "position": [-0.1, 0.0, 2.1], "yaw_deg": 0.0},
    {"foot": "left", "position": [0.1, 0.0, 2.8], "yaw_deg": 0.0},
]
STEP_PARAMS = {"forward_m": 0.7, "lateral_m": 0.0, "rise_m": 0.0, "turn_deg": 0.0}


class Strict(BaseModel):
    """Request bodies: unknown fields refused, and no coercion ("1.0" is no number, "yes" no boolean)."""

    model_config = ConfigDict(extra="forbid", strict=True)


class Footstep(Strict):
    """A footprint: where the ankle's ground point stands and the foot's heading."""

    model_config = ConfigDict(
        extra="forbid", json_schema_extra={"examples": [{"foot": "left", "position": [0.1, 0.0, 0.0], "yaw_deg": 0.0}]}
    )
    foot: Foot = Field(description="Which foot stands on this footprint.")
    position: tuple[Coordinate, Coordinate | None, Coordinate] = Field(
        description="[x, y, z] in metres, +Y up; y may be null to take the terrain's height there (0 without one).",
        strict=False,  # a JSON array is the tuple (its numbers stay strict)
    )
    yaw_deg: Finite = Field(description="Heading of the foot (heel to toe), degrees, counter-clockwise from +Z.")


class Heightfield(Strict):
    """Ground heights on a regular grid: heights[k][i] is the height at (x0 + i*cell_m, z0 + k*cell_m)."""

    origin: Annotated[list[Finite], Field(min_length=2, max_length=2)] = Field(description="[x0, z0] in metres.")
    cell_m: Annotated[float, Field(ge=MIN_CELL_M, le=1000, allow_inf_nan=False)] = Field(description="Grid spacing, metres.")
    heights: Annotated[
        list[Annotated[list[Finite], Field(min_length=1, max_length=TERRAIN_SIDE_CEILING)]],
        Field(min_length=1, max_length=TERRAIN_SIDE_CEILING),
    ] = Field(description="Rows along +Z, columns along +X, metres.")

    @field_validator("heights")
    @classmethod
    def _rectangular(cls, heights: list[list[float]]) -> list[list[float]]:
        width = len(heights[0])
        for k, row in enumerate(heights):
            if len(row) != width:
                raise ValueError(f"heights[{k}] has {len(row)} samples, row 0 has {width}: rows must be equally long")
        return heights


class Terrain(Strict):
    """The ground: swing feet stay above it, missing footprint heights come from it, and a footprint on it
    stands on its slope (the foot tilts onto the plane under the sole; a step's edge under the sole counts
    as level)."""

    heightfield: Heightfield

    @property
    def cell_count(self) -> int:
        heights = self.heightfield.heights
        return len(heights) * len(heights[0])


class WalkRequest(Strict):
    """Footsteps (alternating feet, at least 3) and how to answer."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={"examples": [{"footsteps": STRAIGHT_WALK, "fps": 60, "format": "json"}]},
    )
    footsteps: Annotated[list[Footstep], Field(min_length=3, max_length=FOOTSTEPS_CEILING)]
    fps: Annotated[float, Field(ge=FPS_MIN, le=FPS_MAX, allow_inf_nan=False)] = 60
    format: Format = "json"
    foot_locking: bool = True
    strict: bool = Field(False, description="Parameters outside the library's domain are an error, not clamped.")
    terrain: Terrain | None = None

    def walk_arguments(self, max_frames: int | None = None) -> tuple[list[dict], dict[str, Any]]:
        """(footsteps, what they are checked for) for engine.walk's plan_walk."""
        footsteps = [footstep.model_dump() for footstep in self.footsteps]
        terrain = self.terrain.model_dump() if self.terrain is not None else None
        return footsteps, {"fps": self.fps, "strict": self.strict, "terrain": terrain, "max_frames": max_frames}


class StepRequest(Strict):
    """One step in its own frame: the stance footprint at the origin, yaw 0."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={"examples": [{"foot": "left", "params": STEP_PARAMS, "fps": 60, "format": "json"}]},
    )
    foot: Foot = Field(description="The swing foot.")
    params: Params = Field(default_factory=dict, description="Step parameters by name; missing ones take their typical value.")
    fps: Annotated[float, Field(ge=FPS_MIN, le=FPS_MAX, allow_inf_nan=False)] = 60
    foot_locking: bool = Field(
        True,
        description="Plant the step as a walk does (feet locked on the steady-state footprints by leg IK, swing "
        "foot over the footprints' levels); false: the raw blend of the examples.",
    )
    format: Format = "json"


class WeightsRequest(Strict):
    model_config = ConfigDict(
        extra="forbid", json_schema_extra={"examples": [{"foot": "left", "params": STEP_PARAMS}]}
    )
    foot: Foot = Field(description="The swing foot.")
    params: Params = Field(default_factory=dict)


# ---- live (WebSocket) messages: validated per message, documented here ----------------------------
class LiveStart(Strict):
    type: Literal["start"]
    footsteps: Annotated[list[Footstep], Field(min_length=2, max_length=2)]
    fps: Annotated[float, Field(ge=FPS_MIN, le=FPS_MAX, allow_inf_nan=False)] = 60
    foot_locking: bool = True
    strict: bool = Field(False, description="A footstep whose step is clamped to the library's domain is refused.")
    terrain: Terrain | None = None


class LiveFootstep(Strict):
    type: Literal["footstep"]
    footstep: Footstep


class LiveEnd(Strict):
    type: Literal["end"]


# ---- responses (schemas for OpenAPI; the service writes them with orjson, unvalidated) -------------
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Quat = Annotated[list[float], Field(min_length=4, max_length=4)]


class ParameterSummary(BaseModel):
    name: str
    unit: str
    min: float
    max: float
    typical: float | None = None


class LibrarySummary(BaseModel):
    id: str
    title: str
    example_count: int
    pseudo_example_count: int
    fps: float
    parameters: list[ParameterSummary]


class LibraryList(BaseModel):
    libraries: list[LibrarySummary]


class Joint(BaseModel):
    name: str
    parent: int
    offset: Vec3


class SkeletonOut(BaseModel):
    model_config = ConfigDict(extra="allow")
    joints: list[Joint]


class FootJoints(BaseModel):
    ankle: str
    toe: str


class ExampleSummary(BaseModel):
    name: str
    foot: str
    params: dict[str, float]
    keytimes_s: list[float]


class LibraryDetail(LibrarySummary):
    skeleton: SkeletonOut
    feet: dict[str, FootJoints]
    examples: list[ExampleSummary]
    interpolation: dict[str, Any]


class ClipReport(BaseModel):
    model_config = ConfigDict(extra="allow")
    name: str
    frames: int
    fps: float
    heel_strikes: dict[str, list[int]] = Field(description="Frames of each foot's heel strikes in the clip.")
    toe_offs: dict[str, list[int]]
    steps_found: int
    steps_accepted: int


class ImportReport(BaseModel):
    """What an import of capture made of it: the rig and units it read, and each step found, kept or why not."""

    model_config = ConfigDict(extra="allow")
    library: str
    unit: str = Field(description="The file unit taken, and why.")
    scale_to_m: float
    smooth_hz: float
    rig: dict[str, str] = Field(description="Joint names by rig role.")
    ankle_height_m: float
    notes: list[str]
    clips: list[ClipReport]
    steps_found: int
    steps_accepted: int
    steps_merged: int = Field(description="Accepted steps merged into another as near duplicates.")
    steps_rejected: list[dict[str, Any]] = Field(description="Each step refused, with its reason.")
    accepted: list[dict[str, Any]]
    mirrored: list[str] = Field(description="Examples added as the other foot's mirror of one found.")
    example_count: int
    parameters: list[dict[str, Any]]
    held_at_typical: dict[str, float] = Field(description="Step parameters the capture does not vary, at their value.")
    interpolation: dict[str, Any]


class LibraryImported(LibraryDetail):
    import_: ImportReport | None = Field(None, alias="import", description=(
        "The import's report (capture only: the files of a saved library are taken as they are)."))


class StepInfo(BaseModel):
    model_config = ConfigDict(extra="allow")
    footstep: int
    foot: str
    start_frame: int = Field(description="The step's first frame.")
    end_frame: int = Field(description=(
        "Its last frame (inclusive; the next step starts at end_frame + 1). A step shorter than a frame's time, "
        "at a low frame rate, owns no frame: end_frame = start_frame - 1."))
    params: dict[str, float]
    clamped: bool
    requested: dict[str, float] | None = Field(None, description="The step's parameters as asked for, before clamping.")


class MotionOut(BaseModel):
    """A walk or a step: frames of root positions and local joint rotations [x, y, z, w]."""

    model_config = ConfigDict(extra="allow")
    library: str
    fps: float
    frame_count: int
    skeleton: SkeletonOut
    root_positions: list[Vec3]
    rotations: list[list[Quat]]
    steps: list[StepInfo]
    metrics: dict[str, Any]


class WeightOut(BaseModel):
    example: str
    weight: float


class WeightsOut(BaseModel):
    model_config = ConfigDict(extra="allow")
    library: str
    foot: str
    params: dict[str, float]
    clamped: bool
    weights: list[WeightOut]


class LibraryFailure(BaseModel):
    id: str
    path: str = Field(description="The library's folder, by its name inside STOPY_LIBRARY_DIR.")
    error: str


class HealthOut(BaseModel):
    model_config = ConfigDict(extra="allow")
    status: Literal["ok"]
    libraries: list[str]
    failed: list[LibraryFailure]


class ErrorOut(BaseModel):
    model_config = ConfigDict(extra="allow")
    detail: Any = Field(description="A message, or a list of {footstep, field, message} / {loc, msg}.")
