"""A joint hierarchy: names, parents in topological order, rest offsets, end sites, BVH channels."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")


@dataclass(frozen=True, eq=False)
class Skeleton:
    """`parents[j] < j` for every non-root joint; joint 0 is the root (parent -1)."""

    names: tuple[str, ...]
    parents: np.ndarray  # (J,) int
    offsets: np.ndarray  # (J, 3) rest translation of each joint in its parent's frame
    channels: tuple[tuple[str, ...], ...] = ()  # per joint, BVH channel names in file order
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)  # joint -> end-site offset

    def __post_init__(self):
        parents = np.asarray(self.parents, dtype=int)
        offsets = np.asarray(self.offsets, dtype=float).reshape(-1, 3)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "offsets", offsets)
        if not self.channels:
            default = tuple(
                (POSITION_CHANNELS if p < 0 else ()) + ("Zrotation", "Xrotation", "Yrotation") for p in parents
            )
            object.__setattr__(self, "channels", default)
        object.__setattr__(self, "channels", tuple(tuple(c) for c in self.channels))
        object.__setattr__(self, "end_sites", {int(k): np.asarray(v, dtype=float) for k, v in self.end_sites.items()})
        n = len(self.names)
        if parents.shape != (n,) or offsets.shape != (n, 3) or len(self.channels) != n:
            raise ValueError("skeleton arrays disagree on the joint count")
        if n == 0 or parents[0] != -1 or np.any(parents[1:] < 0) or np.any(parents[1:] >= np.arange(1, n)):
            raise ValueError("parents must be in topological order with a single root at index 0")
        if len(set(self.names)) != n:
            raise ValueError("joint names must be unique")

    @property
    def joint_count(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no joint named {name!r}") from None

    def children(self, joint: int) -> list[int]:
        return [int(j) for j in np.flatnonzero(self.parents == joint)]

    def chain(self, joint: int) -> list[int]:
        """Joints from the root down to `joint`, inclusive."""
        out = []
        while joint >= 0:
            out.append(joint)
            joint = int(self.parents[joint])
        return out[::-1]

    def rotation_order(self, joint: int) -> str:
        """Intrinsic Euler order of the joint's BVH rotation channels, e.g. 'ZXY'."""
        axes = "".join(c[0].upper() for c in self.channels[joint] if c.endswith("rotation"))
        return axes if len(axes) == 3 else "ZXY"

    def has_position_channels(self, joint: int) -> bool:
        return any(c in POSITION_CHANNELS for c in self.channels[joint])

    @property
    def channel_count(self) -> int:
        return sum(len(c) for c in self.channels)

    def scaled(self, scale: float) -> Skeleton:
        return Skeleton(
            self.names,
            self.parents,
            self.offsets * scale,
            self.channels,
            {j: o * scale for j, o in self.end_sites.items()},
        )

    def with_channels(self, channels) -> Skeleton:
        return Skeleton(self.names, self.parents, self.offsets, channels, self.end_sites)

    def __eq__(self, other) -> bool:
        return (
            isinstance(other, Skeleton)
            and self.names == other.names
            and np.array_equal(self.parents, other.parents)
            and np.allclose(self.offsets, other.offsets, atol=1e-9)
        )

    def to_dict(self) -> dict:
        return {
            "joints": [
                {"name": n, "parent": int(p), "offset": [float(x) for x in o]}
                for n, p, o in zip(self.names, self.parents, self.offsets)
            ]
        }


def in_subtrees(parents: np.ndarray, tops: np.ndarray) -> np.ndarray:
    """(J,) whether each joint is one of `tops` or below one (parents come before their children)."""
    out = np.zeros(len(parents), bool)
    out[tops] = True
    for j in range(1, len(parents)):
        out[j] |= out[parents[j]]
    return out
