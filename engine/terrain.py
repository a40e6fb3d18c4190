"""Ground as a regular heightfield: heights[k][i] at (x0 + i*c, z0 + k*c), bilinear, clamped outside."""

from __future__ import annotations

import numbers
from collections.abc import Mapping

import numpy as np

from .values import is_real

MAX_SAMPLES = 1_000_000  # a 1000 x 1000 grid; larger fields are refused rather than slowly parsed
MAX_ABS_M = 1e6  # heights, the origin and the cell size beyond this many metres are refused (no walk needs them)
MIN_CELL_M = 1e-4  # finer grids are refused: no ground is measured finer, and half the smallest float is 0
# A foot's support plane is read from the ground under its sole: heel, middle and toe along the heading
# (metres ahead of the ankle's ground point) and both sides of the middle. Ground that bends up by more than
# PLANAR_TOLERANCE_M across the sole (a step's edge, a stone's rim) is no plane: the foot stays level. Ground
# that bends down under it by less than MAX_HOLLOW_M (the foot of a slope) holds the foot from heel to toe.
SOLE_ALONG_M = (-0.05, 0.06, 0.17)
SOLE_ACROSS_M = 0.04
PLANAR_TOLERANCE_M = 0.004
MAX_HOLLOW_M = 0.02  # a hollow deeper than this under the sole (a riser ahead of the toes) is no slope's foot ...
MAX_GROUND_SLOPE = 1.0  # ... where the ground under the sole, heel to toe, rises or falls steeper than this (an edge)
SOLE_STEP_M = 0.01  # ... sampled this often
MAX_SUPPORT_SLOPE = 0.5  # rise per metre (~27°): steeper ground is not stood on flat-footed
MIN_SUPPORT_SLOPE = 1e-4  # below this the ground counts as level (e.g. rounding on a flat top)


def _sole_axes(yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit (x, z) ahead along heading `yaw`, and across it to the left (+X facing +Z)."""
    return np.array([np.sin(yaw), np.cos(yaw)]), np.array([np.cos(yaw), -np.sin(yaw)])


def sole_points(x: float, z: float, yaw: float) -> np.ndarray:
    """(x, z) (5, 2) under a foot at ground point (x, z) heading `yaw`: heel, middle, toe, and both sides of the middle."""
    ahead, side = _sole_axes(yaw)
    heel, mid, toe = (np.array([x, z]) + d * ahead for d in SOLE_ALONG_M)
    return np.stack([heel, mid, toe, mid + SOLE_ACROSS_M * side, mid - SOLE_ACROSS_M * side])


class TerrainError(ValueError):
    """An invalid terrain description; `.field` names the offending part (e.g. 'heightfield.heights[2][0]')."""

    def __init__(self, field: str, message: str):
        super().__init__(f"terrain.{field}: {message}")
        self.field = field
        self.message = message


def _finite_number(value, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TerrainError(field, f"must be a number, got {type(value).__name__}")
    if not is_real(value):
        raise TerrainError(field, "must be finite")
    return float(value)


class Terrain:
    """A heightfield; `height(x, z)` works on arrays of any shape."""

    def __init__(self, origin, cell_m: float, heights):
        self.origin = np.asarray(origin, dtype=float).reshape(2)
        self.cell_m = float(cell_m)
        self.heights = np.asarray(heights, dtype=float)
        if self.heights.ndim != 2 or self.heights.size == 0:
            raise TerrainError("heightfield.heights", "must be a non-empty 2-D grid")
        if not (np.all(np.isfinite(self.origin)) and np.isfinite(self.cell_m) and self.cell_m >= MIN_CELL_M):
            raise TerrainError("heightfield", f"origin must be finite and cell_m at least {MIN_CELL_M:g} m")
        if not np.all(np.isfinite(self.heights)):
            raise TerrainError("heightfield.heights", "must be finite")
        too_far = np.argwhere(np.abs(self.heights) > MAX_ABS_M)
        if len(too_far):
            k, i = too_far[0]
            raise TerrainError(f"heightfield.heights[{k}][{i}]", f"must lie within ±{MAX_ABS_M:g} m, got {self.heights[k, i]:g}")
        if np.any(np.abs(self.origin) > MAX_ABS_M) or self.cell_m > MAX_ABS_M:
            raise TerrainError("heightfield", f"origin and cell_m must lie within ±{MAX_ABS_M:g} m")

    @classmethod
    def flat(cls, height: float = 0.0) -> Terrain:
        return cls([0.0, 0.0], 1.0, [[height]])

    @classmethod
    def from_spec(cls, spec) -> Terrain | None:
        """Validate the JSON form `{"heightfield": {"origin", "cell_m", "heights"}}` (or the inner dict).

        None stays None; a Terrain passes through. Errors name the field and, for heights, the index.
        """
        if spec is None or isinstance(spec, Terrain):
            return spec
        if not isinstance(spec, Mapping):
            raise TerrainError("heightfield", "terrain must be an object with a 'heightfield'")
        hf = spec.get("heightfield", spec) if "heightfield" in spec else spec
        if not isinstance(hf, Mapping):
            raise TerrainError("heightfield", "must be an object with origin, cell_m and heights")
        for key in ("origin", "cell_m", "heights"):
            if key not in hf:
                raise TerrainError(f"heightfield.{key}", "is required")
        origin = hf["origin"]
        if not isinstance(origin, (list, tuple, np.ndarray)) or len(origin) != 2:
            raise TerrainError("heightfield.origin", "must be [x0, z0]")
        origin = [_finite_number(v, f"heightfield.origin[{i}]") for i, v in enumerate(origin)]
        cell = _finite_number(hf["cell_m"], "heightfield.cell_m")
        if cell < MIN_CELL_M:
            raise TerrainError("heightfield.cell_m", f"must be at least {MIN_CELL_M:g} m, got {cell:g}")
        rows = hf["heights"]
        if isinstance(rows, np.ndarray):
            rows = rows.tolist()
        if not isinstance(rows, (list, tuple)) or not rows:
            raise TerrainError("heightfield.heights", "must be a non-empty list of rows")
        width = None
        for k, row in enumerate(rows):
            if not isinstance(row, (list, tuple)) or not row:
                raise TerrainError(f"heightfield.heights[{k}]", "must be a non-empty list of numbers")
            if width is None:
                width = len(row)
                if len(rows) * width > MAX_SAMPLES:
                    raise TerrainError("heightfield.heights", f"more than {MAX_SAMPLES} samples")
            elif len(row) != width:
                raise TerrainError(f"heightfield.heights[{k}]", f"has {len(row)} samples, row 0 has {width}")
        try:
            grid = np.array(rows, dtype=float)
        except (TypeError, ValueError, OverflowError):  # OverflowError: an integer beyond a float
            grid = None
        if grid is None or not np.all(np.isfinite(grid)):
            for k, row in enumerate(rows):
                for i, v in enumerate(row):
                    _finite_number(v, f"heightfield.heights[{k}][{i}]")
        return cls(origin, cell, grid)

    def to_spec(self) -> dict:
        return {
            "heightfield": {
                "origin": self.origin.tolist(),
                "cell_m": self.cell_m,
                "heights": self.heights.tolist(),
            }
        }

    def height(self, x, z) -> np.ndarray:
        """Ground height at (x, z), bilinear between samples, the edge value beyond the grid."""
        x = np.asarray(x, dtype=float)
        z = np.asarray(z, dtype=float)
        rows, cols = self.heights.shape
        u = np.clip((x - self.origin[0]) / self.cell_m, 0.0, cols - 1)
        v = np.clip((z - self.origin[1]) / self.cell_m, 0.0, rows - 1)
        i0 = np.minimum(np.floor(u).astype(int), max(cols - 2, 0))
        k0 = np.minimum(np.floor(v).astype(int), max(rows - 2, 0))
        i1 = np.minimum(i0 + 1, cols - 1)
        k1 = np.minimum(k0 + 1, rows - 1)
        a = u - i0
        b = v - k0
        h = self.heights
        bottom = h[k0, i0] * (1.0 - a) + h[k0, i1] * a
        top = h[k1, i0] * (1.0 - a) + h[k1, i1] * a
        return bottom * (1.0 - b) + top * b

    def support(self, x: float, z: float, yaw: float) -> tuple[np.ndarray, float]:
        """Slope (dy/dx, dy/dz) (2,) of the plane a foot at ground point (x, z) heading `yaw` stands on (zero
        where the ground under the sole is not one plane, see PLANAR_TOLERANCE_M), and how far that plane lies
        above the ground at (x, z): 0, but over a hollow, where the sole spans it from heel to toe."""
        ahead, side = _sole_axes(yaw)
        pts = sole_points(x, z, yaw)
        heel, toe = pts[0], pts[2]
        h = self.height(pts[:, 0], pts[:, 1])
        (a0, a1, a2), (b0, b1) = SOLE_ALONG_M, (SOLE_ACROSS_M, -SOLE_ACROSS_M)
        with np.errstate(all="ignore"):  # absurd heights overflow: then there is no plane
            along = (h[2] - h[0]) / (a2 - a0)
            across = (h[3] - h[4]) / (b0 - b1)
            # how far the middle lies above (> 0: a crest) or below (< 0: a hollow) the heel-toe and side-side lines
            off = np.array([h[1] - (h[0] + along * (a1 - a0)), h[1] - 0.5 * (h[3] + h[4])])
            slope = along * ahead + across * side
            size = float(np.hypot(*slope))
        # one plane; or a shallow hollow (the foot of a slope), which the sole spans from heel to toe: tilted
        # onto it, as on its plane, not level with its toes in the rising ground
        rests = np.all(off <= PLANAR_TOLERANCE_M) and (np.all(off >= -MAX_HOLLOW_M) or self._no_edge(heel, toe))
        if not (rests and np.isfinite(size)):
            return np.zeros(2), 0.0
        # (a line all but level is level: rounding on a flat top; over a hollow it still lies above the ground)
        scale = min(1.0, MAX_SUPPORT_SLOPE / size) if size >= MIN_SUPPORT_SLOPE else 0.0
        # the heel-toe line at the ankle's ground point, over the ground there (on one plane, none)
        above = float(h[0] - a0 * along * scale - self.height(x, z))
        return slope * scale, max(above, 0.0)

    def heel_ground(self, x: float, z: float, yaw: float) -> float:
        """The ground the back of a foot at ground point (x, z) heading `yaw` stands on: the lower of the heights at
        that point and under its heel (SOLE_ALONG_M[0] along the heading); its toes may reach into a riser ahead."""
        heel = np.array([x, z]) + SOLE_ALONG_M[0] * _sole_axes(yaw)[0]
        return float(self.height(np.array([x, heel[0]]), np.array([z, heel[1]])).min())

    def _no_edge(self, heel: np.ndarray, toe: np.ndarray) -> bool:
        """Whether the ground from heel to toe (each (x, z)) is all slopes no steeper than MAX_GROUND_SLOPE: a valley
        the sole spans (its toe tip went 22 mm into the far side of one of 30 % slopes), not a riser's edge."""
        count = int(np.ceil(np.linalg.norm(toe - heel) / SOLE_STEP_M)) + 1
        along = heel + np.linspace(0.0, 1.0, count)[:, None] * (toe - heel)
        h = self.height(along[:, 0], along[:, 1])
        with np.errstate(all="ignore"):
            steepest = np.max(np.abs(np.diff(h))) * (count - 1) / np.linalg.norm(toe - heel)
        return bool(steepest <= MAX_GROUND_SLOPE)

    def highest_between(self, a, b, half_width: float) -> float:
        """The highest ground within `half_width` of the line from a to b (each (x, z)): sampled along it (at least
        every half cell, at most 400 samples) on it and at both sides."""
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        way = b - a
        length = float(np.hypot(*way))
        count = int(min(max(np.ceil(length / (0.5 * self.cell_m)), 1), 400)) + 1
        side = np.array([way[1], -way[0]]) / length if length > 0.0 else np.array([1.0, 0.0])
        pts = (a + np.linspace(0.0, 1.0, count)[:, None] * way)[:, None] + np.array([-1.0, 0.0, 1.0])[:, None] * half_width * side
        return float(self.height(pts[..., 0], pts[..., 1]).max())

    def height_at(self, points) -> np.ndarray:
        """Ground height below points (..., 3) (their x and z)."""
        p = np.asarray(points, dtype=float)
        return self.height(p[..., 0], p[..., 2])
