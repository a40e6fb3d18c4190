"""Writes the example courses (walk request bodies) in this folder: `python examples/make_courses.py`.

Each course is a list of footprints (alternating feet, ankle ground points and headings) and, where
the ground is not flat, a terrain heightfield the footprints stand on.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
HALF_WIDTH = 0.1  # each foot's centre line this far from the path
RISER = 0.17
TREAD = 0.32
ON_TREAD = 0.09  # ankle this far past a stair's back edge: heel and toe tip both on the tread


def footprints(centre: np.ndarray, headings_deg: np.ndarray, first: str = "left", heights=None) -> list[dict]:
    """Footprints alternating feet, each HALF_WIDTH to its side of the centre-line point, facing its heading."""
    out = []
    for i, (p, h) in enumerate(zip(centre, headings_deg)):
        foot = first if i % 2 == 0 else ("right" if first == "left" else "left")
        yaw = np.radians(h)
        left = np.array([np.cos(yaw), -np.sin(yaw)])  # the heading's left (+X at yaw 0)
        side = 1.0 if foot == "left" else -1.0
        x, z = p + side * HALF_WIDTH * left
        y = None if heights is None else heights[i]
        out.append({"foot": foot, "position": [round(float(x), 4), y if y is None else round(float(y), 4),
                                               round(float(z), 4)], "yaw_deg": round(float(h), 3)})
    return out


def path(step_lengths, headings_deg, start=(0.0, 0.0)) -> np.ndarray:
    """Centre-line points: each the previous one advanced by its step length along the mean heading."""
    pts = [np.asarray(start, dtype=float)]
    for i in range(1, len(headings_deg)):
        h = np.radians(0.5 * (headings_deg[i] + headings_deg[i - 1]))
        pts.append(pts[-1] + step_lengths[i - 1] * np.array([np.sin(h), np.cos(h)]))
    return np.array(pts)


def along_z_heightfield(z0: float, z1: float, cell: float, height_of_z) -> dict:
    """Heights varying along z only: two columns, the edge clamp extends them sideways."""
    z = z0 + cell * np.arange(int(np.ceil((z1 - z0) / cell)) + 1)
    h = np.round(height_of_z(z), 4)
    return {"heightfield": {"origin": [-0.01, float(z0)], "cell_m": cell, "heights": [[float(v), float(v)] for v in h]}}


def straight() -> dict:
    n = 12
    return {"footsteps": footprints(path([0.7] * n, np.zeros(n)), np.zeros(n)), "fps": 60}


def curve() -> dict:
    n = 16
    radius, arc = 2.4, 0.62  # turn left on a circle: ~15° of heading per step
    theta = arc / radius * np.arange(n)
    centre = np.stack([radius * (1 - np.cos(theta)), radius * np.sin(theta)], axis=-1)
    headings = np.degrees(theta)  # heading 0 faces +Z, a left turn is positive yaw (towards +X)
    return {"footsteps": footprints(centre, headings), "fps": 60}


def zigzag() -> dict:
    headings = np.array([0, 0, 20, 40, 40, 20, 0, -20, -40, -40, -20, 0, 20, 40, 40, 20, 0, 0], dtype=float)
    return {"footsteps": footprints(path([0.62] * len(headings), headings), headings), "fps": 60}


def stairs() -> dict:
    """Three level steps, six stairs up (0.17 m risers), a landing, six stairs down, level again."""
    ups, downs = 6, 6
    z_up = 1.3 + 0.6 - ON_TREAD  # back edge of the first stair
    z_top = z_up + (ups - 1) * TREAD  # the last "stair" up is the landing at 6 risers
    top_len = 1.3
    z_down = z_top + top_len  # back edge of the first stair down (5 risers high)

    def height(z):
        z = np.asarray(z, dtype=float)
        up = np.clip(np.floor((z - z_up) / TREAD) + 1, 0, ups)
        down = np.clip(ups - 1 - np.floor((z - z_down) / TREAD), 0, ups)
        return RISER * np.where(z < z_down, up, down)

    zs = [0.0, 0.65, 1.3]
    zs += [z_up + k * TREAD + ON_TREAD for k in range(ups)]
    zs += [zs[-1] + 0.55]
    zs += [z_down + k * TREAD + ON_TREAD for k in range(downs)]
    zs += [zs[-1] + 0.6, zs[-1] + 1.25, zs[-1] + 1.9]
    zs = np.array(zs)
    centre = np.stack([np.zeros_like(zs), zs], axis=-1)
    heights = height(zs)
    terrain = along_z_heightfield(-1.0, float(zs[-1] + 1.0), 0.02, height)
    return {"footsteps": footprints(centre, np.zeros(len(zs)), heights=heights), "fps": 60, "terrain": terrain}


def slope() -> dict:
    """Level, up an 8 % incline, a short crest, down it, level: footprint heights come from the terrain."""
    grade = 0.08
    z_a, z_b, z_c, z_d = 1.6, 4.6, 5.6, 8.6

    def height(z):
        z = np.asarray(z, dtype=float)
        up = grade * np.clip(z - z_a, 0, z_b - z_a)
        down = grade * np.clip(z - z_c, 0, z_d - z_c)
        return up - down

    n = 17
    centre = path([0.62] * n, np.zeros(n))
    terrain = along_z_heightfield(-1.0, 12.0, 0.1, height)
    return {"footsteps": footprints(centre, np.zeros(n)), "fps": 60, "terrain": terrain}


def stones() -> dict:
    """Stepping stones over a dip (0.3 m below): uneven gaps, tops at uneven heights."""
    gaps = [0.6, 0.5, 0.72, 0.45, 0.66, 0.55, 0.78, 0.5, 0.62, 0.48, 0.7]
    tops = [0.0, 0.0, 0.06, -0.04, 0.1, 0.03, 0.12, 0.0, -0.06, 0.04, 0.0, 0.0]
    n = len(tops)
    centre = path(gaps, np.zeros(n))
    prints = footprints(centre, np.zeros(n), heights=tops)
    cell = 0.025
    x0, z0 = -0.5, -0.6
    xs = x0 + cell * np.arange(41)
    zs = z0 + cell * np.arange(int(np.ceil((centre[-1, 1] + 1.2 - z0) / cell)) + 1)
    heights = np.full((len(zs), len(xs)), -0.3)
    for fp in prints:
        x, y, z = fp["position"]
        inside_x = np.abs(xs - x) <= 0.13
        inside_z = np.abs(zs - (z + 0.075)) <= 0.17  # the foot spans -0.05 .. +0.20 around the ankle
        heights[np.ix_(inside_z, inside_x)] = y
    # Level ground before the first and after the last stone.
    heights[zs <= centre[1, 1] - 0.2] = np.maximum(heights[zs <= centre[1, 1] - 0.2], 0.0)
    heights[zs >= centre[-2, 1] + 0.3] = np.maximum(heights[zs >= centre[-2, 1] + 0.3], 0.0)
    terrain = {"heightfield": {"origin": [x0, z0], "cell_m": cell, "heights": np.round(heights, 4).tolist()}}
    return {"footsteps": prints, "fps": 60, "terrain": terrain}


def platform() -> dict:
    """Level, a step up onto a 0.25 m platform, along it, a step down off it, level again (no stairs): the foot
    leaves the platform from where it stood level, not from a stair above."""
    height_m, z_on, z_off = 0.25, 1.9 + 0.3, 1.9 + 0.3 + 2.4  # the platform's edges

    def height(z):
        z = np.asarray(z, dtype=float)
        return np.where((z >= z_on) & (z < z_off), height_m, 0.0)

    zs = np.array([0.0, 0.65, 1.3, 1.9, 2.5, 3.1, 3.7, 4.3, 4.9, 5.5, 6.1, 6.7, 7.3])
    centre = np.stack([np.zeros_like(zs), zs], axis=-1)
    terrain = along_z_heightfield(-1.0, float(zs[-1] + 1.0), 0.02, height)
    return {"footsteps": footprints(centre, np.zeros(len(zs))), "fps": 60, "terrain": terrain}


COURSES = {"straight": straight, "curve": curve, "zigzag": zigzag, "stairs": stairs, "slope": slope, "stones": stones,
           "platform": platform}


def main() -> None:
    for name, make in COURSES.items():
        (HERE / f"{name}.json").write_text(json.dumps(make(), separators=(",", ":")) + "\n")
        print(f"wrote examples/{name}.json")


if __name__ == "__main__":
    main()
