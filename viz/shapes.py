"""Pure-numpy placement math for the viewer's markers (no meshcat, no server).

meshcat cylinders and cones have their axis along the local y axis, centred on the origin;
an arrow is a unit-height shaft cylinder scaled along y to the arrow's length, plus a head
cone of fixed size at the tip.
"""

from __future__ import annotations

import numpy as np

#: Arrows shorter than this (m) are hidden rather than drawn with a degenerate direction.
MIN_ARROW_LENGTH = 1e-4


def translation(p: np.ndarray) -> np.ndarray:
    """(4, 4) pure translation by ``p`` (3,)."""
    t = np.eye(4)
    t[:3, 3] = p
    return t


def rotation_y_to(direction: np.ndarray) -> np.ndarray:
    """(3, 3) rotation taking the unit y axis onto the unit vector ``direction`` (3,).

    The shortest-arc rotation (axis ``y x d``), written out: ``I + K + K^2 / (1 + d_y)``.
    """
    dx, dy, dz = (float(v) for v in direction)
    n = (dx * dx + dy * dy + dz * dz) ** 0.5
    dx, dy, dz = dx / n, dy / n, dz / n
    if dy < -1.0 + 1e-12:  # opposite: half turn about x
        return np.diag([1.0, -1.0, -1.0])
    a = 1.0 / (1.0 + dy)
    return np.array([[1.0 - a * dx * dx, dx, -a * dx * dz],
                     [-dx, dy, -dz],
                     [-a * dx * dz, dz, 1.0 - a * dz * dz]])


def arrow_transforms(start: np.ndarray, vector: np.ndarray, head_length: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Placements of an arrow from ``start`` (3,) along ``vector`` (3,), m.

    Returns:
        ``(shaft, head)`` (4, 4) transforms for a unit-height y-axis cylinder and a y-axis cone
        of height ``head_length`` (the head's tip at ``start + vector``), or None when the arrow
        is shorter than :data:`MIN_ARROW_LENGTH`. The shaft ends where the head begins; an
        arrow shorter than its head is all head, scaled down.
    """
    start = np.asarray(start, dtype=float)
    vector = np.asarray(vector, dtype=float)
    length = float(np.sqrt(vector @ vector))
    if not np.isfinite(length) or length < MIN_ARROW_LENGTH:
        return None
    rot = rotation_y_to(vector)
    axis = rot[:, 1]
    head = min(head_length, length)
    shaft_length = max(length - head, 1e-6)
    shaft = np.eye(4)
    shaft[:3, :3] = rot
    shaft[:3, 1] *= shaft_length
    shaft[:3, 3] = start + axis * (shaft_length / 2)
    tip = np.eye(4)
    tip[:3, :3] = rot * (head / head_length)
    tip[:3, 3] = start + axis * (length - head / 2)
    return shaft, tip


def floor_rotation(slope: float, axis: str = "y") -> np.ndarray:
    """(3, 3) rotation of a floor inclined by ``slope`` rad about the world ``axis`` ("x" or "y").

    The convention of ``backends.SimConfig``: a rotation about the axis through the origin.
    """
    if axis not in ("x", "y"):
        raise ValueError(f"axis must be 'x' or 'y', got {axis!r}")
    c, s = np.cos(slope), np.sin(slope)
    if axis == "x":
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def grid_segments(half_size: float, spacing: float) -> np.ndarray:
    """(2 M, 3) end points of a square grid in the z = 0 plane, as segments one ``spacing`` long.

    Lines every ``spacing`` m over ``[-half_size, half_size]`` in x and y; rows 2k, 2k+1 are the
    ends of segment k.
    """
    n = int(round(half_size / spacing))
    ticks = np.arange(-n, n + 1) * spacing
    a, b = np.meshgrid(ticks, ticks[:-1], indexing="ij")  # a: the line's coordinate, b: segment start
    a, b = a.ravel(), b.ravel()
    zeros = np.zeros_like(a)
    along_y = np.stack([np.stack([a, b, zeros], 1), np.stack([a, b + spacing, zeros], 1)], 1)
    along_x = along_y[:, :, [1, 0, 2]]
    return np.concatenate([along_y, along_x]).reshape(-1, 3)


def rgb_int(rgba: np.ndarray) -> int:
    """``0xRRGGBB`` of an (4,) or (3,) colour with components in [0, 1]."""
    r, g, b = (int(round(255 * float(np.clip(x, 0.0, 1.0)))) for x in np.asarray(rgba)[:3])
    return (r << 16) | (g << 8) | b
