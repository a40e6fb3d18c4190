"""Weighted combination of example motions in generic time (SEED §3): an exact path and a grid fast path.

Both bring every example's quaternion into the hemisphere of one per-joint reference before summing,
so weights may be negative (extrapolation) and q/-q never cancel.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from . import quat
from .motion import Motion
from .skeleton import Skeleton
from .timewarp import generic_grid, generic_time, generic_time_inverse, stack_keytimes

Sampler = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def align_examples(rotations: np.ndarray) -> np.ndarray:
    """Quaternions (n, ..., 4) of n examples, each flipped into the hemisphere of their common reference.

    The reference is the normalised sum after aligning to example 0: one deterministic rule shared by
    the exact and the fast path.
    """
    rot = np.asarray(rotations, dtype=float)
    ref = quat.normalize(np.sum(quat.align_hemisphere(rot, rot[0]), axis=0))
    return quat.align_hemisphere(rot, ref)


def weighted_pose(weights: np.ndarray, roots: np.ndarray, rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Σ w_l·root_l and normalise(Σ w_l·q_l) of hemisphere-aligned examples: roots (n, ..., 3), rotations (n, ..., 4)."""
    w = np.asarray(weights, dtype=float)
    root = np.tensordot(w, roots, axes=1)
    rot = quat.normalize(np.tensordot(w, rotations, axes=1))
    return root, rot


class StepBlend:
    """One blended step: its keytimes (K,) and a pose sampler evaluable at any times (seconds)."""

    def __init__(self, skeleton: Skeleton, keytimes: np.ndarray, sampler: Sampler, weights: np.ndarray | None = None):
        self.skeleton = skeleton
        self.keytimes = np.asarray(keytimes, dtype=float)
        self.weights = weights
        self._sampler = sampler

    @property
    def duration(self) -> float:
        return float(self.keytimes[-1] - self.keytimes[0])

    def sample(self, times) -> tuple[np.ndarray, np.ndarray]:
        """Root positions (T, 3) and local rotations (T, J, 4) at `times` (T,) on the blend's own clock."""
        return self._sampler(np.atleast_1d(np.asarray(times, dtype=float)))

    def frame_times(self, fps: float) -> np.ndarray:
        """K_0 + i/fps for i = 0 .. round(duration·fps): the last frame lands on the last keytime."""
        count = int(round(self.duration * fps)) + 1
        return np.minimum(self.keytimes[0] + np.arange(count) / fps, self.keytimes[-1])

    def to_motion(self, fps: float) -> Motion:
        """Frames at K_0, K_0 + 1/fps, ... covering [K_0, K_last]."""
        root, rot = self.sample(self.frame_times(fps))
        return Motion(self.skeleton, fps, root, rot)


class ClipBank:
    """The frames of many clips in one array, so that all of them are sampled in one batched call
    (the same lerp / slerp between frames as Motion.sample)."""

    def __init__(self, motions: Sequence[Motion]):
        counts = np.array([m.frame_count for m in motions])
        self.counts = counts
        self.offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
        self.fps = np.array([m.fps for m in motions])
        self.roots = np.concatenate([m.root_positions for m in motions])
        self.rotations = np.concatenate([m.rotations for m in motions])

    def __len__(self) -> int:
        return self.counts.size

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Clip l's pose at times[l] (n, T) seconds, clamped to the clip: roots (n, T, 3), rotations (n, T, J, 4)."""
        counts = self.counts[:, None]
        f = np.clip(np.asarray(times, dtype=float) * self.fps[:, None], 0.0, counts - 1)
        i0 = np.minimum(np.floor(f).astype(int), np.maximum(counts - 2, 0))
        i1 = np.minimum(i0 + 1, counts - 1)
        a = f - i0
        g0, g1 = self.offsets[:, None] + i0, self.offsets[:, None] + i1
        root = self.roots[g0] + a[..., None] * (self.roots[g1] - self.roots[g0])
        joints = self.rotations.shape[1]
        rot = quat.slerp(self.rotations[g0], self.rotations[g1], np.broadcast_to(a[..., None], a.shape + (joints,)))
        return root, rot


def blend_exact(
    motions: Sequence[Motion] | ClipBank, keytimes: np.ndarray, weights: np.ndarray, times: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """SEED §3 at `times` (T,): keytimes Σ w K, g0 = g_M(t), poses M_l(g_l⁻¹(g0)), weighted sums, normalise."""
    bank = motions if isinstance(motions, ClipBank) else ClipBank(motions)
    k = np.asarray(keytimes, dtype=float)
    w = np.asarray(weights, dtype=float)
    g0 = generic_time(times, w @ k)
    roots, rots = bank.sample(generic_time_inverse(g0, k))  # every example at its own time for g0
    return weighted_pose(w, roots, align_examples(rots))


def exact_step(skeleton: Skeleton, motions: Sequence[Motion] | ClipBank, keytimes: np.ndarray,
               weights: np.ndarray) -> StepBlend:
    bank = motions if isinstance(motions, ClipBank) else ClipBank(motions)
    k = np.asarray(keytimes, dtype=float)
    w = np.asarray(weights, dtype=float)
    return StepBlend(skeleton, w @ k, lambda t: blend_exact(bank, k, w, t), w)


def auto_samples_per_interval(motions: Sequence[Motion], keytimes: np.ndarray, per_frame: int = 6,
                              low: int = 8, high: int = 256) -> np.ndarray:
    """Grid density per keytime interval: `per_frame` grid samples per source frame of the example that
    spends the most frames in that interval.

    The exact path follows each clip's frames (slerp between them, so kinks at every frame); a grid this
    dense keeps the fast path's linear interpolation within a small fraction of one frame's motion.
    """
    fps = np.array([m.fps for m in motions])
    frames = (np.diff(np.asarray(keytimes, dtype=float), axis=1) * fps[:, None]).max(axis=0)
    return np.clip(np.ceil(per_frame * frames), low, high).astype(int)


def _nlerp_sample(motion: Motion, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cheap pose sampling (lerp / unrolled nlerp between frames): enough to see where a motion bends."""
    f = np.clip(times * motion.fps, 0.0, motion.frame_count - 1)
    i0 = np.minimum(np.floor(f).astype(int), max(motion.frame_count - 2, 0))
    i1 = np.minimum(i0 + 1, motion.frame_count - 1)
    a = (f - i0)[:, None]
    rot = quat.unroll(motion.rotations, axis=0)
    root = motion.root_positions[i0] + a * (motion.root_positions[i1] - motion.root_positions[i0])
    return root, quat.normalize(rot[i0] + a[..., None] * (rot[i1] - rot[i0]))


def adaptive_generic_grid(motions: Sequence[Motion], keytimes: np.ndarray, counts: np.ndarray,
                          probe_factor: int = 2, floor: float = 0.1) -> np.ndarray:
    """Generic times with counts[i] samples in keytime interval i, denser where the examples bend most.

    On a probe grid `probe_factor` times finer, the bend is the largest second difference over examples
    and joints (quaternion components; root in metres); samples equidistribute its square root (the
    density that evens out linear interpolation error), mixed with a uniform share `floor`.
    """
    k = np.asarray(keytimes, dtype=float)
    fine = generic_grid(k.shape[1], counts * probe_factor)
    bend = np.zeros(fine.size)
    for m, t in zip(motions, generic_time_inverse(fine, k)):
        root, rot = _nlerp_sample(m, t)
        d2 = np.zeros(fine.size)
        d2[1:-1] = np.maximum(np.abs(rot[2:] - 2 * rot[1:-1] + rot[:-2]).max(axis=(1, 2)),
                              np.abs(root[2:] - 2 * root[1:-1] + root[:-2]).max(axis=1))
        bend = np.maximum(bend, d2)
    density = np.sqrt(bend)
    out = []
    starts = np.concatenate([[0], np.cumsum(counts * probe_factor)])
    for i, c in enumerate(counts):
        seg = density[starts[i] : starts[i + 1] + 1]
        cell = 0.5 * (seg[1:] + seg[:-1])
        cell = cell + floor * max(cell.mean(), 1e-12)
        cum = np.concatenate([[0.0], np.cumsum(cell)])
        cum /= cum[-1]
        # c samples in [i, i+1): equal shares of the cumulative density
        out.append(np.interp(np.arange(c) / c, cum, fine[starts[i] : starts[i + 1] + 1]))
    return np.concatenate(out + [np.array([k.shape[1] - 1.0])])


class GenericGrid:
    """Examples resampled once onto a shared generic-time grid, hemispheres fixed: rows of one matrix X.

    Row l of `matrix` holds example l's keytimes (K), root positions (S·3) and aligned rotations (S·J·4),
    so a blend of any weights is one weighted sum w·X.
    """

    def __init__(self, motions: Sequence[Motion], keytimes: np.ndarray, samples_per_interval=None):
        """`samples_per_interval` (an int or one per keytime interval) gives a uniform grid; None places
        `auto_samples_per_interval` samples in each interval where the examples' motion bends most."""
        k = stack_keytimes(keytimes)
        self.skeleton = motions[0].skeleton
        if samples_per_interval is None:
            self.samples_per_interval = auto_samples_per_interval(motions, k)
            self.generic = adaptive_generic_grid(motions, k, self.samples_per_interval)
        else:
            # samples in each keytime interval (K-1,)
            self.samples_per_interval = np.broadcast_to(np.asarray(samples_per_interval, dtype=int), (k.shape[1] - 1,)).copy()
            self.generic = generic_grid(k.shape[1], self.samples_per_interval)  # (S,)
        roots, rots = ClipBank(motions).sample(generic_time_inverse(self.generic, k))  # (n, S, ...)
        rots = align_examples(quat.unroll(rots, axis=1))
        self.keytime_count = k.shape[1]
        self.joint_count = rots.shape[2]
        n = k.shape[0]
        self.matrix = np.concatenate([k, roots.reshape(n, -1), rots.reshape(n, -1)], axis=1)

    def mirrored(self, motions: Sequence[Motion], joint_map: np.ndarray) -> GenericGrid:
        """The grid of the mirror images `motions` of this grid's examples (x -> -x, left <-> right joints),
        derived from this one instead of resampling: sampling, unrolling and alignment commute with it."""
        if self.matrix is None:
            raise ValueError("the grid's matrix was released")
        out = object.__new__(GenericGrid)
        out.__dict__.update(self.__dict__)
        out.skeleton = motions[0].skeleton
        keys, roots, rots = self.split(self.matrix)
        roots = roots * np.array([-1.0, 1.0, 1.0])
        rots = rots[:, :, joint_map] * np.array([1.0, -1.0, -1.0, 1.0])
        n = keys.shape[0]
        out.matrix = np.concatenate([keys, roots.reshape(n, -1), rots.reshape(n, -1)], axis=1)
        return out

    @property
    def sample_count(self) -> int:
        return self.generic.size

    def split(self, row: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A (combined) row (..., F) -> keytimes (..., K), roots (..., S, 3), unnormalised rotations (..., S, J, 4)."""
        kc, s, j = self.keytime_count, self.sample_count, self.joint_count
        lead = row.shape[:-1]
        keys = row[..., :kc]
        roots = row[..., kc : kc + 3 * s].reshape(lead + (s, 3))
        rots = row[..., kc + 3 * s :].reshape(lead + (s, j, 4))
        return keys, roots, rots

    def keytime_poses(self, row: np.ndarray, indices: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """Roots (..., len(indices), 3) and normalised rotations (..., len(indices), J, 4) at keytimes `indices`."""
        _, roots, rots = self.split(row)
        offsets = np.concatenate([[0], np.cumsum(self.samples_per_interval)])
        at = [int(offsets[i % self.keytime_count]) for i in indices]
        return roots[..., at, :], quat.normalize(rots[..., at, :, :])

    def release(self) -> None:
        """Drop the example matrix once the fast blender holds a·X and r·X (it is rebuilt from the clips on load)."""
        self.matrix = None

    def keytime_examples(self, indices: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """Every example's aligned pose at keytimes `indices`: roots (n, T, 3), rotations (n, T, J, 4)."""
        return self.keytime_poses(self.matrix, indices)

    def step(self, row: np.ndarray, weights: np.ndarray | None = None) -> StepBlend:
        """The StepBlend of one combined row w·X (F,)."""
        keys, roots, rots = self.split(np.asarray(row, dtype=float))
        return StepBlend(self.skeleton, keys, grid_sampler(keys, roots, rots, self.generic), weights)

    def blend(self, weights: np.ndarray) -> StepBlend:
        w = np.asarray(weights, dtype=float)
        return self.step(w @ self.matrix, w)


def grid_sampler(keytimes: np.ndarray, roots: np.ndarray, rotations: np.ndarray, generic: np.ndarray) -> Sampler:
    """Sampler of a blended grid at generic times `generic` (S,): linear in generic time between grid
    samples (nlerp for rotations, which may be unnormalised sums)."""
    last = roots.shape[0] - 1
    index = np.arange(last + 1, dtype=float)

    def sample(times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.interp(generic_time(times, keytimes), generic, index)
        i0 = np.minimum(np.floor(x).astype(int), max(last - 1, 0))
        i1 = np.minimum(i0 + 1, last)
        f = (x - i0)[:, None]
        root = roots[i0] + f * (roots[i1] - roots[i0])
        # normalise only the grid samples in use, not the whole grid
        q0 = quat.normalize(rotations[i0])
        q1 = quat.align_hemisphere(quat.normalize(rotations[i1]), q0)
        rot = quat.normalize(q0 + f[..., None] * (q1 - q0))
        return root, rot

    return sample


class FastBlender:
    """Fast path: with aX = a·X and rX = r·X precomputed, Σ w_i(p)·X_i = A(p)·aX + R(p)·rX over active RBFs only."""

    def __init__(self, grid: GenericGrid, weights, dtype=np.float32):
        self.grid = grid
        self.weights = weights
        # float32 halves the memory of these (N, F) arrays; their rounding (~1e-7) is far below the grid's
        # error. The keytime columns stay float64 so step durations are exact.
        kc = grid.keytime_count
        self.ak, self.rk = weights.a @ grid.matrix[:, :kc], weights.r @ grid.matrix[:, :kc]
        self.ax = (weights.a @ grid.matrix[:, kc:]).astype(dtype)  # (d'+1, F - K)
        self.rx = (weights.r @ grid.matrix[:, kc:]).astype(dtype)  # (N, F - K)

    def row(self, params: np.ndarray) -> np.ndarray:
        """Blended grid row (F,) for one parameter point (d,): cost O((d' + active RBFs)·F)."""
        lin, rbf = self.weights.basis(np.asarray(params, dtype=float))
        active = np.flatnonzero(rbf)
        keys = lin @ self.ak + rbf[active] @ self.rk[active]
        poses = lin.astype(self.ax.dtype) @ self.ax + rbf[active].astype(self.rx.dtype) @ self.rx[active]
        return np.concatenate([keys, poses.astype(float)])

    def step(self, params: np.ndarray) -> StepBlend:
        return self.grid.step(self.row(params))
