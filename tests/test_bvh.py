"""BVH reader/writer: the CMU capture, odd-but-valid files, malformed files, round trips."""

from __future__ import annotations

import numpy as np
import pytest

from engine import quat
from engine.bvh import BVHError, parse_bvh, read_bvh, write_bvh


def test_reads_every_cmu_file(cmu_files):
    for path in cmu_files:
        lines = path.read_text().replace("\r\n", "\n").split("\n")
        start = next(i for i, line in enumerate(lines) if line.strip().lower().startswith("frame time"))
        frame_lines = [line for line in lines[start + 1 :] if line.strip()]
        m = read_bvh(path)
        assert m.frame_count == len(frame_lines)
        assert m.skeleton.channel_count == len(frame_lines[0].split())
        assert np.allclose(np.linalg.norm(m.rotations, axis=-1), 1.0)


def test_cmu_round_trip(cmu_files):
    for path in cmu_files:
        m = read_bvh(path)
        back = parse_bvh(write_bvh(m))
        assert quat.angle_between(m.rotations, back.rotations).max() < 1e-6
        assert np.abs(m.root_positions - back.root_positions).max() < 1e-6
