"""Weighted combination of example motions in generic time (SEED §3): an exact path and a grid fast path."""

# Both bring every example's quaternion into the hemisphere of one per-joint reference before summing,
# so weights may be negative (extrapolation) and q/-q never cancel.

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
        """K_0 + i/fps up to the first at or past K_last, which is held at K_last: the last frame is the heel
        strike, less than a frame after the one before (as a walk's steps end)."""
        count = int(np.ceil(self.duration * fps - 1e-9)) + 1
        return np.minimum(self.keytimes[0] + np.arange(count) / fps, self.keytimes[-1])

    def to_motion(self, fps: float) -> Motion:
        """Frames at K_0, K_0 + 1/fps, ... covering [K_0, K_last], the last at K_last."""
        root, rot = self.sample(self.frame_times(fps))
        return Motion(self.skeleton, fps, root, rot)


StepsSampler = Callable[[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None], tuple[np.ndarray, np.ndarray]]


class StepBlends:
    """Several blended steps of one foot: keytimes (S, K) and one sampler for all of them, so a walk
    blends its steps in a few array operations instead of a few per step."""

    def __init__(self, keytimes: np.ndarray, sampler: StepsSampler):
        self.keytimes = np.asarray(keytimes, dtype=float).reshape(-1, np.shape(keytimes)[-1])
        self._sampler = sampler

    @classmethod
    def of(cls, blends: Sequence[StepBlend]) -> StepBlends:
        """The steps of separately made blends (e.g. a library without a shared grid), sampled one by one."""
        blends = list(blends)
        keytimes = np.stack([b.keytimes for b in blends])

        def one_by_one(step: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            root = rot = None
            for s in np.unique(step):
                rows = np.flatnonzero(step == s)
                r, q = blends[s].sample(times[rows])
                if root is None:
                    root, rot = np.empty((times.size,) + r.shape[1:]), np.empty((times.size,) + q.shape[1:])
                root[rows], rot[rows] = r, q
            return root, rot

        def sample(step, times, toward=None, share=None) -> tuple[np.ndarray, np.ndarray]:
            root, rot = one_by_one(step, times)
            if toward is None:
                return root, rot
            # the other step at the same generic time; its pose mixed in by `share` (normalised sums: nlerp)
            generic = generic_time(times[:, None], keytimes[step])
            r2, q2 = one_by_one(toward, generic_time_inverse(generic, keytimes[toward])[:, 0])
            f = np.asarray(share, dtype=float)
            q2 = quat.align_hemisphere(q2, rot)
            return root + f[:, None] * (r2 - root), quat.normalize(rot + f[:, None, None] * (q2 - rot))

        return cls(keytimes, sample)

    def __len__(self) -> int:
        return self.keytimes.shape[0]

    def sample(self, step, times, toward=None, share=None) -> tuple[np.ndarray, np.ndarray]:
        """Poses at `times` (T,), each on the clock of its step `step` (T,): roots (T, 3), rotations (T, J, 4).

        With `toward` (T,), other steps, and `share` (T,) in [0, 1]: the blends whose weights are that share of
        the way from each row's step to its `toward` step's, at the same generic time (the step's clock)."""
        times = np.atleast_1d(np.asarray(times, dtype=float))
        step = np.broadcast_to(np.asarray(step, dtype=int), times.shape)
        if toward is None:
            return self._sampler(step, times, None, None)
        toward = np.broadcast_to(np.asarray(toward, dtype=int), times.shape)
        share = np.broadcast_to(np.asarray(share, dtype=float), times.shape)
        return self._sampler(step, times, toward, share)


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


def auto_samples_per_interval(motions: Sequence[Motion], keytimes: np.ndarray, per_frame: int = 16,
                              low: int = 8, high: int = 2048) -> np.ndarray:
    """Grid density per keytime interval: `per_frame` grid samples per source frame of the example that
    spends the most frames in that interval.

    The exact path follows each clip's frames (slerp between them, so kinks at every frame); linear
    interpolation on the grid cuts those kinks by at most about (grid step / 4)·(slope change), so the
    fast path's error falls in proportion to the grid step. On the built-in library 6 per frame gave up to
    3e-3 rad at the domain's corners, 12 gave 9.6e-4, 16 gives ~8e-4 (31 MB of float32 poses, shared by
    both feet); a step's cost does not grow with the density (only the samples in use are blended).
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


MAX_GRID_BYTES = 1_000_000_000  # one foot's grid (the default library's: 42 MB before its still columns are dropped)
GRID_CHUNK = 128  # grid samples resampled at a time while building (bounds the temporary float64 arrays)


class GenericGrid:
    """Examples resampled once onto a shared generic-time grid, hemispheres fixed.

    A pose is one row of C = 3 + 4·J columns (root position, then hemisphere-aligned rotations). `poses`
    (S, n, V) float32 holds, at each of the S grid samples, every example's values of the V columns that
    differ between examples (`varying`); the others (joints no example moves differently, e.g. a still
    arm) are the same for all and kept once in `common` (S, C - V), since Σ w_l·x = (Σ w)·x. The samples a
    step needs are one `np.take` along axis 0 and their blend is one small weighted sum. A mirrored grid
    shares these arrays with its twin and applies the reflection (a column permutation and signs) to the
    sums.
    """

    def __init__(self, motions: Sequence[Motion], keytimes: np.ndarray, samples_per_interval=None,
                 dtype=np.float32):
        """`samples_per_interval` (an int or one per keytime interval) gives a uniform grid; None places
        `auto_samples_per_interval` samples in each interval where the examples' motion bends most."""
        k = stack_keytimes(keytimes)
        self.skeleton = motions[0].skeleton
        if samples_per_interval is None:
            self.samples_per_interval = auto_samples_per_interval(motions, k)
            self.generic = adaptive_generic_grid(motions, k, self.samples_per_interval)
        else:
            counts = np.asarray(samples_per_interval, dtype=int)
            if counts.ndim > 1 or counts.size not in (1, k.shape[1] - 1):
                raise ValueError(f"samples_per_interval gives {counts.size} numbers for {k.shape[1] - 1} keytime "
                                 f"intervals: give one, or one per interval")
            self.samples_per_interval = np.broadcast_to(counts, (k.shape[1] - 1,)).copy()  # (K-1,)
            self.generic = generic_grid(k.shape[1], self.samples_per_interval)  # (S,)
        self.keytimes = k  # (n, K)
        self.joint_count = motions[0].skeleton.joint_count
        self.columns: tuple[np.ndarray, np.ndarray] | None = None  # (permutation, signs) of a mirrored grid
        n, s = k.shape[0], self.generic.size
        self.column_count = 3 + 4 * self.joint_count
        size = s * n * self.column_count * np.dtype(dtype).itemsize
        if size > MAX_GRID_BYTES:
            raise ValueError(f"the generic-time grid of {n} examples at {s} samples each would take {size / 1e6:,.0f} MB, "
                             f"more than {MAX_GRID_BYTES / 1e6:,.0f} MB: fewer examples, or fewer samples_per_interval")
        poses = np.empty((s, n, self.column_count), dtype=dtype)
        at = self.keytime_sample_indices()
        self.keytime_samples = np.empty((n, k.shape[1], self.column_count))  # float64, for refinement
        bank, previous = ClipBank(motions), None
        for a in range(0, s, GRID_CHUNK):
            b = min(a + GRID_CHUNK, s)
            roots, rots = bank.sample(generic_time_inverse(self.generic[a:b], k))  # (n, s', ...)
            if previous is not None:  # continue the unrolled signs across chunks
                rots = quat.unroll(np.concatenate([previous, rots], axis=1), axis=1)[:, 1:]
            else:
                rots = quat.unroll(rots, axis=1)
            previous = rots[:, -1:]
            rows = np.concatenate([roots, align_examples(rots).reshape(n, b - a, -1)], axis=2)  # (n, s', C)
            poses[a:b] = rows.transpose(1, 0, 2)
            inside = (at >= a) & (at < b)
            self.keytime_samples[:, inside] = rows[:, at[inside] - a]
        # a column whose examples agree to 1e-9 everywhere is common to all (error <= Σ|w|·1e-9)
        varying = np.any(poses.max(axis=1) - poses.min(axis=1) > 1e-9, axis=0)
        self.varying, self.constant = np.flatnonzero(varying), np.flatnonzero(~varying)
        self.poses = np.ascontiguousarray(poses[:, :, self.varying])  # (S, n, V)
        self.common = np.ascontiguousarray(poses[:, 0, self.constant])  # (S, C - V)
        self._destinations = self._column_joints = None

    ARRAYS = ("samples_per_interval", "generic", "varying", "constant", "poses", "common")

    def to_arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        """The fitted grid's arrays (not a mirror's: it shares its twin's), for `from_arrays`."""
        if self.columns is not None:
            raise ValueError("a mirrored grid is made from its twin, not stored")
        return {prefix + k: getattr(self, k) for k in self.ARRAYS}

    @classmethod
    def from_arrays(cls, motions: Sequence[Motion], keytimes: np.ndarray, arrays, prefix: str = "") -> GenericGrid | None:
        """The grid of `motions` from arrays of `to_arrays` (no resampling), or None when they do not fit
        these examples (then build it). It holds no keytime samples: it serves a fitted library."""
        try:
            values = {k: np.asarray(arrays[prefix + k]) for k in cls.ARRAYS}
        except KeyError:
            return None
        k = stack_keytimes(keytimes)
        out = object.__new__(cls)
        out.skeleton = motions[0].skeleton
        out.joint_count = out.skeleton.joint_count
        out.column_count = 3 + 4 * out.joint_count
        out.keytimes, out.columns, out.keytime_samples = k, None, None
        out.__dict__.update(values)
        n, s = k.shape[0], values["generic"].size
        columns = np.sort(np.concatenate([values["varying"], values["constant"]]))
        if (values["poses"].shape != (s, n, values["varying"].size) or values["common"].shape != (s, values["constant"].size)
                or not np.array_equal(columns, np.arange(out.column_count)) or values["samples_per_interval"].size != k.shape[1] - 1):
            return None
        out._destinations = out._column_joints = None
        return out

    def keytime_sample_indices(self) -> np.ndarray:
        """Grid index of each keytime (K,)."""
        return np.concatenate([[0], np.cumsum(self.samples_per_interval)])

    def mirrored(self, motions: Sequence[Motion], joint_map: np.ndarray) -> GenericGrid:
        """The grid of the mirror images `motions` of this grid's examples (x -> -x, left <-> right joints),
        sharing this one's poses: sampling, unrolling, alignment and blending all commute with it."""
        out = object.__new__(GenericGrid)
        out.__dict__.update(self.__dict__)
        out.skeleton = motions[0].skeleton
        jm = np.asarray(joint_map, dtype=int)
        perm = np.concatenate([np.arange(3), 3 + (4 * jm[:, None] + np.arange(4)).ravel()])
        sign = np.concatenate([[-1.0, 1.0, 1.0], np.tile([1.0, -1.0, -1.0, 1.0], jm.size)])
        if self.columns is not None:  # the mirror of a mirror: compose
            perm, sign = self.columns[0][perm], self.columns[1][perm] * sign
        out.columns = (perm, sign)
        out._destinations = None
        if self.keytime_samples is not None:
            out.keytime_samples = self.keytime_samples[..., perm] * sign
        return out

    @property
    def sample_count(self) -> int:
        return self.generic.size

    @property
    def nbytes(self) -> int:
        """Bytes of the fast-path arrays (shared ones count once per grid)."""
        return int(self.poses.nbytes + self.common.nbytes + self.generic.nbytes + self.keytimes.nbytes)

    def unmirror(self, rows: np.ndarray) -> np.ndarray:
        """Rows (..., C) summed from the shared poses -> this grid's own (mirrored when it is a mirror)."""
        if self.columns is None:
            return rows
        return rows[..., self.columns[0]] * self.columns[1]

    def destinations(self) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray | None]:
        """Columns of this grid's own rows that the varying and the constant columns of the shared poses
        land in, with their signs (None: unchanged): the mirror applied while the sums are written."""
        if self._destinations is None:
            if self.columns is None:
                self._destinations = (self.varying, None, self.constant, None)
            else:
                perm, sign = self.columns
                inverse = np.empty_like(perm)
                inverse[perm] = np.arange(perm.size)
                v, c = inverse[self.varying], inverse[self.constant]
                self._destinations = (v, sign[v], c, sign[c])
        return self._destinations

    def split(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rows (..., C) -> root positions (..., 3), unnormalised rotations (..., J, 4)."""
        return rows[..., :3], rows[..., 3:].reshape(rows.shape[:-1] + (self.joint_count, 4))

    def release(self) -> None:
        """Drop the float64 keytime samples once the library is fitted (refinement is their only user)."""
        self.keytime_samples = None

    def keytime_examples(self, indices: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """Every example's aligned pose at keytimes `indices`: roots (n, T, 3), rotations (n, T, J, 4)."""
        if self.keytime_samples is None:
            raise ValueError("the grid's keytime samples were released")
        kc = self.keytimes.shape[1]
        roots, rots = self.split(self.keytime_samples[:, [int(i) % kc for i in indices]])
        return roots, quat.normalize(rots)

    def example_poses(self, indices: np.ndarray) -> np.ndarray:
        """Every example's (unblended) pose rows at grid samples `indices` (T,): (T, n, C), this grid's own."""
        idx = np.asarray(indices, dtype=int)
        rows = np.empty((idx.size, self.keytimes.shape[0], self.column_count))
        rows[..., self.varying] = self.poses[idx]
        rows[..., self.constant] = self.common[idx][:, None, :]
        return self.unmirror(rows)

    def blended_columns(self, weights: np.ndarray, indices: np.ndarray, step: np.ndarray | None = None,
                        toward: np.ndarray | None = None, share: np.ndarray | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
        """Σ_l w_l·pose_l at grid samples `indices` (T,), as the shared poses' varying columns (T, V) float32
        and constant columns (T, C - V); `assemble` makes poses of them. `weights` is (n,), or (S, n) with
        `step` (T,) naming the weights of each sample; with `toward` (T,) and `share` (T,) a sample's weights
        are that share of the way from its step's to its `toward` step's."""
        w = np.asarray(weights, dtype=float)
        indices = np.asarray(indices, dtype=int)
        if step is None:
            w, step = w[None], np.zeros(indices.size, dtype=int)
        S = w.shape[0]
        # only the samples in use, only the columns that differ between examples; one step (or pair of
        # steps) at a time: its samples fit in cache between the gather and the weighted sums
        group = step if toward is None else step * S + toward
        order = np.argsort(group, kind="stable")
        cuts = np.flatnonzero(np.diff(group[order])) + 1
        w32 = w.astype(self.poses.dtype)
        varying = np.empty((indices.size, self.varying.size), dtype=self.poses.dtype)
        for rows in np.split(order, cuts) if indices.size else ():
            s, t = int(step[rows[0]]), (int(toward[rows[0]]) if toward is not None else -1)
            samples = np.take(self.poses, indices[rows], axis=0)
            if t < 0 or t == s:
                varying[rows] = np.matmul(w32[s], samples)
            else:  # each row's own mix of the two steps' weights: one weighted sum a row
                mixed = (w[s] + share[rows, None] * (w[t] - w[s])).astype(self.poses.dtype)
                varying[rows] = np.matmul(mixed[:, None, :], samples)[:, 0]
        sums = w.sum(axis=1)
        total = sums[step] if toward is None else sums[step] + share * (sums[toward] - sums[step])
        return varying, quat.scaled(np.take(self.common, indices, axis=0), total)

    def assemble(self, varying: np.ndarray, constant: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Columns of `blended_columns` -> this grid's own roots (T, 3), unnormalised rotations (T, J, 4)."""
        rows = np.empty((varying.shape[0], self.column_count))
        to_varying, varying_sign, to_constant, constant_sign = self.destinations()
        rows[:, to_varying] = varying if varying_sign is None else varying * varying_sign
        rows[:, to_constant] = constant if constant_sign is None else constant * constant_sign
        return self.split(rows)

    def blended_samples(self, weights: np.ndarray, indices: np.ndarray, step: np.ndarray | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
        """Σ_l w_l·pose_l at grid samples `indices` (T,): roots (T, 3), unnormalised rotations (T, J, 4).
        `weights` is (n,), or (S, n) with `step` (T,) naming the weights of each sample."""
        return self.assemble(*self.blended_columns(weights, indices, step))

    def column_joints(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The joint each varying and each constant column belongs to (J for the root position), and the
        0/1 matrices (V, J + 1), (C - V, J + 1) that sum a row's columns per joint."""
        if self._column_joints is None:
            joint = np.concatenate([[self.joint_count] * 3, np.repeat(np.arange(self.joint_count), 4)])
            jv, jc = joint[self.varying], joint[self.constant]
            eye = np.eye(self.joint_count + 1)
            self._column_joints = (jv, jc, eye[jv], eye[jc])
        return self._column_joints

    def blend(self, weights: np.ndarray) -> StepBlend:
        w = np.asarray(weights, dtype=float)
        steps = self.blend_steps(w[None])
        return StepBlend(self.skeleton, steps.keytimes[0], lambda t: steps.sample(0, t), w)

    def blend_steps(self, weights: np.ndarray) -> StepBlends:
        """The blends with weights (S, n), one step each."""
        w = np.atleast_2d(np.asarray(weights, dtype=float))
        return StepBlends(w @ self.keytimes, grid_sampler(self, w, w @ self.keytimes))


def grid_sampler(grid: GenericGrid, weights: np.ndarray, keytimes: np.ndarray) -> StepsSampler:
    """Sampler of the blends with weights (S, n) and keytimes (S, K) on `grid`: each time maps to generic
    time on its step's keytimes and to the two grid samples around it; only those are blended, then lerped
    (rotations along the shorter arc, then normalised). Times outside [K_0, K_last] hold the end poses."""
    last = grid.sample_count - 1
    index = np.arange(last + 1, dtype=float)
    keys = np.asarray(keytimes, dtype=float)

    def sample(step: np.ndarray, times: np.ndarray, toward=None, share=None) -> tuple[np.ndarray, np.ndarray]:
        generic = generic_time(times[:, None], keys[step])[:, 0]
        x = np.interp(generic, grid.generic, index)  # clamped to the grid: the end poses are held
        i0 = np.minimum(x.astype(int), max(last - 1, 0))
        f = (x - i0)[:, None]
        t = x.size
        pair = (None, None) if toward is None else (np.concatenate([toward, toward]), np.concatenate([share, share]))
        varying, constant = grid.blended_columns(weights, np.concatenate([i0, np.minimum(i0 + 1, last)]),
                                                 np.concatenate([step, step]), *pair)
        v0, v1 = varying[:t].astype(float), varying[t:].astype(float)
        c0, c1 = constant[:t], constant[t:]
        # lerp of the two blended (unnormalised) sums, then normalise: within 2e-6 rad of nlerp between the
        # normalised sums on the default library, since a sum's norm barely changes over one grid step.
        # Along the shorter arc: a joint whose two sums point apart takes -q1. Their dot products come from
        # the shared poses' columns (a mirror moves and signs whole rotations, which keeps every dot product).
        joint_v, joint_c, sum_v, sum_c = grid.column_joints()
        apart = ((v0 * v1) @ sum_v + (c0 * c1) @ sum_c)[:, :-1] < 0.0  # the root's position never flips
        if np.any(apart):
            flip = np.concatenate([apart, np.zeros((t, 1), bool)], axis=1)
            gv, gc = np.where(flip[:, joint_v], -f, f), np.where(flip[:, joint_c], -f, f)
        else:
            gv = gc = f
        roots, rots = grid.assemble(v0 * (1.0 - f) + gv * v1, c0 * (1.0 - f) + gc * c1)
        return roots, quat.normalize(rots)

    return sample


class FastBlender:
    """Fast path: w(p) over the examples, then only the grid samples a step's output times touch are
    blended (in StepBlend.sample), so a step costs O(n·output frames), not O(n·grid size)."""

    def __init__(self, grid: GenericGrid, weights):
        self.grid = grid
        self.weights = weights

    def grid_poses(self, params: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The whole blended grid for one parameter point (for tests): keytimes (K,), roots (S, 3),
        unnormalised rotations (S, J, 4)."""
        w = self.weights(np.asarray(params, dtype=float))
        roots, rots = self.grid.blended_samples(w, np.arange(self.grid.sample_count))
        return w @ self.grid.keytimes, roots, rots

    def step(self, params: np.ndarray) -> StepBlend:
        return self.grid.blend(self.weights(np.asarray(params, dtype=float)))

    def steps(self, params: np.ndarray) -> StepBlends:
        """The blends at parameter points (S, d)."""
        return self.grid.blend_steps(self.weights(np.atleast_2d(np.asarray(params, dtype=float))))
