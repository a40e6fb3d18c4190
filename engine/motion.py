"""A motion: a skeleton animated by root translation and local joint quaternions at a fixed fps."""

from __future__ import annotations

import numpy as np

from . import quat
from .kinematics import forward_kinematics
from .skeleton import Skeleton


class Motion:
    """Root positions (F, 3) in world, local rotations (F, J, 4) relative to the parent.

    `translations` (F, J, 3), when given, holds per-frame local translations of
    joints that have BVH position channels; elsewhere the skeleton's offsets apply.
    """

    def __init__(
        self,
        skeleton: Skeleton,
        fps: float,
        root_positions: np.ndarray,
        rotations: np.ndarray,
        translations: np.ndarray | None = None,
    ):
        self.skeleton = skeleton
        self.fps = float(fps)
        self.root_positions = np.asarray(root_positions, dtype=float).reshape(-1, 3)
        self.rotations = np.asarray(rotations, dtype=float)
        self.translations = None if translations is None else np.asarray(translations, dtype=float)
        f, j = self.rotations.shape[:2]
        if self.rotations.shape != (f, skeleton.joint_count, 4) or self.root_positions.shape[0] != f:
            raise ValueError("motion arrays disagree with the skeleton or with each other")
        if self.translations is not None and self.translations.shape != (f, j, 3):
            raise ValueError("translations must be (frames, joints, 3)")
        if not self.fps > 0:
            raise ValueError("fps must be positive")

    @property
    def frame_count(self) -> int:
        return self.rotations.shape[0]

    @property
    def duration(self) -> float:
        """Seconds from the first frame to the last (0 without frames)."""
        return max(self.frame_count - 1, 0) / self.fps

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.frame_count) / self.fps

    def local_positions(self) -> np.ndarray:
        """Local translation of every joint at every frame, (F, J, 3); row 0 is the root in world."""
        if self.translations is not None:
            pos = self.translations.copy()
        else:
            pos = np.broadcast_to(self.skeleton.offsets, self.rotations.shape[:2] + (3,)).copy()
        pos[:, 0] = self.root_positions
        return pos

    def global_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """Global rotations (F, J, 4) and positions (F, J, 3) of all joints at all frames."""
        return forward_kinematics(self.skeleton.parents, self.local_positions(), self.rotations)

    def global_positions(self) -> np.ndarray:
        return self.global_transforms()[1]

    def turn_speeds(self) -> np.ndarray:
        """How fast each joint turns between consecutive frames, degrees per second (F-1, J): the angle between
        its local rotations times the frame rate (the root's is its world rotation)."""
        r = self.rotations
        return np.degrees(quat.angle_between(r[1:], r[:-1])) * self.fps

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Pose at arbitrary times (seconds, clamped to the clip): lerp translations, slerp rotations."""
        f = np.clip(np.asarray(times, dtype=float) * self.fps, 0.0, self.frame_count - 1)
        i0 = np.minimum(np.floor(f).astype(int), max(self.frame_count - 2, 0))
        i1 = np.minimum(i0 + 1, self.frame_count - 1)
        a = f - i0
        root = self.root_positions[i0] + a[..., None] * (self.root_positions[i1] - self.root_positions[i0])
        rot = quat.slerp(self.rotations[i0], self.rotations[i1], np.broadcast_to(a[..., None], a.shape + (self.skeleton.joint_count,)))
        trans = None
        if self.translations is not None:
            trans = self.translations[i0] + a[..., None, None] * (self.translations[i1] - self.translations[i0])
        return root, rot, trans

    def at_times(self, times: np.ndarray, fps: float | None = None) -> Motion:
        """A new motion made of the poses at `times`."""
        root, rot, trans = self.sample(times)
        return Motion(self.skeleton, fps or self.fps, root, rot, trans)

    def resample(self, fps: float) -> Motion:
        """Same motion at another frame rate, covering the same duration."""
        n = int(round(self.duration * fps)) + 1
        return self.at_times(np.arange(n) / fps, fps)

    def slice(self, start: int, stop: int | None = None) -> Motion:
        """Frames [start, stop) as a new motion."""
        return self[start:stop]

    def __getitem__(self, sl: slice) -> Motion:
        if not isinstance(sl, slice):
            raise TypeError("index a motion with a slice of frames")
        trans = None if self.translations is None else self.translations[sl]
        return Motion(self.skeleton, self.fps, self.root_positions[sl], self.rotations[sl], trans)
