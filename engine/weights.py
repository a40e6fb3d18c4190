"""Cardinal weights w(p) by scattered interpolation: least-squares hyperplane over [1, p] plus cubic B-spline RBFs."""

# Parameters are scaled per dimension by the examples' range; a parameter that never varies is dropped.

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class WeightsError(ValueError):
    """Parameter points from which no cardinal interpolation can be built."""


def cubic_bspline(x: np.ndarray) -> np.ndarray:
    """Cubic B-spline of distance x in units of the radius: 1 at 0, C² smooth, 0 from x >= 1."""
    u = 2.0 * np.abs(np.asarray(x, dtype=float))
    uu = u * u
    inner = 1.0 - 1.5 * uu + 0.75 * uu * u
    rest = np.maximum(2.0 - u, 0.0)
    outer = 0.25 * rest * rest * rest  # products, not powers: several times faster
    return np.where(u < 1.0, inner, outer)


class CardinalWeights:
    """w(p) = A(p)·a + R(p)·r with A = [1, p] and R_j a cubic B-spline centred on point j.

    Fitted on `points` (N, d) with target weight vectors `values` (N, n): the first n points are the
    examples (values = identity), any further ones are pseudo-examples with their own target weights.
    The hyperplane is fitted by least squares on the examples only, so pseudo-examples change the
    weights only within the support of the RBFs; the RBFs interpolate the residuals at every point.
    """

    ARRAYS = ("kept", "lo", "scale", "centers", "radii", "a", "r")

    def __init__(self, kept, lo, scale, centers, radii, a, r):
        self.kept = np.asarray(kept, dtype=bool)  # (d,) dimensions that vary among the examples
        self.lo = np.asarray(lo, dtype=float)  # (d',) offset and scale of the kept dimensions
        self.scale = np.asarray(scale, dtype=float)
        self.centers = np.asarray(centers, dtype=float)  # (N, d') in scaled units
        self.radii = np.asarray(radii, dtype=float)  # (N,)
        self.a = np.asarray(a, dtype=float)  # (d'+1, n)
        self.r = np.asarray(r, dtype=float)  # (N, n)

    @property
    def example_count(self) -> int:
        return self.a.shape[1]

    @property
    def point_count(self) -> int:
        return self.centers.shape[0]

    @classmethod
    def fit(
        cls,
        points: np.ndarray,
        values: np.ndarray | None = None,
        *,
        names: Sequence[str] | None = None,
        dimension_names: Sequence[str] | None = None,
        example_count: int | None = None,
        linear_from: CardinalWeights | None = None,
    ) -> CardinalWeights:
        """Fit on `points` (N, d); `values` (N, n) defaults to the identity (N = n examples).

        Raises WeightsError for duplicate points (naming them), non-finite values, or fewer examples
        than varying dimensions + 1 (the hyperplane would be under-determined). `linear_from`, a fit on
        the same examples, lends its scaling and hyperplane (refinement refits only the RBF part).
        """
        p = np.asarray(points, dtype=float)
        if p.ndim != 2 or p.shape[0] == 0:
            raise WeightsError(f"parameter points must be (count, dimensions), got shape {p.shape}")
        n_pts, d = p.shape
        v = np.eye(n_pts) if values is None else np.asarray(values, dtype=float)
        n = v.shape[1] if example_count is None else example_count
        if v.shape != (n_pts, n) or n > n_pts:
            raise WeightsError(f"target weights must be (points, examples), got {v.shape} for {n_pts} points")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
            raise WeightsError("parameter points and target weights must be finite")
        names = list(names) if names is not None else [f"point {i}" for i in range(n_pts)]
        dims = list(dimension_names) if dimension_names is not None else [f"p{i}" for i in range(d)]

        ex = p[:n]
        lo, hi = ex.min(axis=0), ex.max(axis=0)
        span = hi - lo
        kept = span > 1e-12 * np.maximum(1.0, np.abs(hi))
        scaled = (p[:, kept] - lo[kept]) / span[kept]
        dk = int(kept.sum())

        diff = scaled[:, None, :] - scaled[None, :, :]
        dist = np.sqrt(np.sum(diff * diff, axis=-1))
        np.fill_diagonal(dist, np.inf)
        i, j = np.unravel_index(np.argmin(dist), dist.shape) if n_pts > 1 else (0, 0)
        if n_pts > 1 and dist[i, j] < 1e-9:
            raise WeightsError(
                f"{names[min(i, j)]} and {names[max(i, j)]} have the same parameters "
                f"({', '.join(f'{k}={x:g}' for k, x in zip(dims, p[i]))}); remove or merge one"
            )
        if n < dk + 1:
            raise WeightsError(
                f"{n} examples cannot span {dk} varying parameters ({', '.join(np.array(dims)[kept])}); "
                f"need at least {dk + 1}"
            )
        if linear_from is not None and linear_from.a.shape == (dk + 1, n) and np.array_equal(linear_from.kept, kept):
            a = linear_from.a
        else:
            basis = np.concatenate([np.ones((n, 1)), scaled[:n]], axis=1)
            if np.linalg.matrix_rank(basis) < dk + 1:
                raise WeightsError("the examples' parameter points lie in a lower-dimensional plane; vary them independently")
            a = np.linalg.lstsq(basis, v[:n], rcond=None)[0]  # (d'+1, n), P·a = I in the least-squares sense

        # An example's radius is twice the distance to its nearest other example, so inserting
        # pseudo-examples leaves the examples' own RBFs alone; a pseudo-example's radius is twice the
        # distance to its nearest other point of any kind.
        if n_pts == 1:
            radii = np.ones(1)
        elif n > 1:
            radii = np.concatenate([2.0 * dist[:n, :n].min(axis=1), 2.0 * dist[n:].min(axis=1)])
        else:
            radii = 2.0 * dist.min(axis=1)
        full = np.concatenate([np.ones((n_pts, 1)), scaled], axis=1)
        residual = v - full @ a
        np.fill_diagonal(dist, 0.0)
        q = cubic_bspline(dist / radii[None, :])  # Q_ij = R_j(p_i)
        try:
            r = np.linalg.solve(q, residual)
        except np.linalg.LinAlgError:
            raise WeightsError("the RBF system is singular for these parameter points") from None
        return cls(kept, lo[kept], span[kept], scaled, radii, a, r)

    def scale_points(self, params: np.ndarray) -> np.ndarray:
        """Points (..., d) in the library's parameter order -> scaled kept coordinates (..., d')."""
        p = np.asarray(params, dtype=float)
        if p.shape[-1] != self.kept.size:
            raise WeightsError(f"expected {self.kept.size} parameters, got {p.shape[-1]}")
        return (p[..., self.kept] - self.lo) / self.scale

    def basis(self, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Linear basis A(p) (..., d'+1) and RBF values R(p) (..., N)."""
        s = self.scale_points(params)
        lin = np.concatenate([np.ones(s.shape[:-1] + (1,)), s], axis=-1)
        diff = s[..., None, :] - self.centers
        dist = np.sqrt(np.sum(diff * diff, axis=-1))
        return lin, cubic_bspline(dist / self.radii)

    def __call__(self, params: np.ndarray) -> np.ndarray:
        """Weights (..., n) of the examples at parameter points (..., d); they sum to 1."""
        lin, rbf = self.basis(params)
        return lin @ self.a + rbf @ self.r

    def to_arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        return {prefix + k: getattr(self, k) for k in self.ARRAYS}

    @classmethod
    def from_arrays(cls, arrays, prefix: str = "", examples: int | None = None,
                    dims: int | None = None) -> CardinalWeights | None:
        """The weights of `to_arrays`, or None where they do not fit `examples` examples of `dims` parameters
        (or a key is missing)."""
        try:
            kept, lo, scale, centers, radii, a, r = (np.asarray(arrays[prefix + k]) for k in cls.ARRAYS)
        except KeyError:
            return None
        k, n = int(kept.sum()), a.shape[-1] if a.ndim == 2 else -1  # (kept: which of the parameters vary)
        if (kept.ndim != 1 or kept.dtype != bool or lo.shape != (k,) or scale.shape != (k,) or a.shape != (k + 1, n)
                or centers.ndim != 2 or centers.shape[1] != k or radii.shape != (centers.shape[0],)
                or r.shape != (centers.shape[0], n) or (examples is not None and n != examples)
                or (dims is not None and kept.size != dims)):
            return None
        return cls(kept, lo, scale, centers, radii, a, r)
