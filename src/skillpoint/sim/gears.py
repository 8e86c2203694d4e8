"""Gear geometry: a visual mesh with teeth and a bore, and convex collision pieces.

MuJoCo collides a mesh as its convex hull, which would fill the bore. So a gear collides through
rings of boxes (box-box and capsule-box have dedicated, robust colliders):

* the bore ring: ``n`` boxes whose inner faces are tangent to the bore radius (an inscribed regular
  polygon), spanning radially to the hub radius and vertically over the whole gear height;
* the disc ring: fewer, wider boxes from inside the hub to the tooth roots, over the disc thickness.

Boxes of one body never collide with each other, so they may overlap. Teeth are visual only.
The gear frame's origin is the centre of its bottom face; +z runs along the bore.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BoxPiece:
    """One collision box: centre, orientation (w, x, y, z) and half extents in the gear frame."""

    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    half: tuple[float, float, float]


def ring_of_boxes(
    r_in: float, r_out: float, n: int, z0: float, z1: float, phase: float = 0.0
) -> list[BoxPiece]:
    """Boxes forming a ring whose inner boundary is a regular n-gon with inscribed radius ``r_in``.

    Each box spans radially from ``r_in`` to ``r_out`` (centre at ``r_in + t/2``) and tangentially by
    ``(r_in + t) * tan(pi / n)`` to each side, so neighbours overlap and leave no gap at the outer edge.
    """
    if not 0 < r_in < r_out:
        raise ValueError(f"need 0 < r_in < r_out, got {r_in}, {r_out}")
    if n < 3:
        raise ValueError(f"a ring needs at least 3 boxes, got {n}")
    t = r_out - r_in
    half_tangential = r_out * math.tan(math.pi / n)
    pieces = []
    for i in range(n):
        a = phase + 2 * math.pi * i / n
        r = r_in + t / 2
        pieces.append(
            BoxPiece(
                pos=(r * math.cos(a), r * math.sin(a), (z0 + z1) / 2),
                quat=(math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)),
                half=(t / 2, half_tangential, (z1 - z0) / 2),
            )
        )
    return pieces


def gear_outline(tip_radius: float, root_radius: float, teeth: int) -> np.ndarray:
    """Tooth profile as a closed polygon, (4 * teeth, 2), counter-clockwise.

    Each tooth is a trapezoid: root -> tip flank -> tip land -> root flank, with the tip land narrower
    than the root gap, like an involute tooth seen from afar.
    """
    pts = []
    pitch = 2 * math.pi / teeth
    for i in range(teeth):
        a = i * pitch
        for frac, r in ((0.0, root_radius), (0.18, tip_radius), (0.42, tip_radius), (0.60, root_radius)):
            ang = a + frac * pitch
            pts.append((r * math.cos(ang), r * math.sin(ang)))
    return np.asarray(pts)


def _prism_between(
    outer: np.ndarray, inner: np.ndarray, z0: float, z1: float
) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of a prism between an outer and an inner closed polygon with matched vertex counts.

    Faces: top annulus, bottom annulus, outer wall, inner wall. Vertices are duplicated per face group,
    so MuJoCo's normals stay sharp at the edges.
    """
    m = len(outer)
    verts: list[tuple[float, float, float]] = []
    faces: list[tuple[int, int, int]] = []

    def add_strip(a: np.ndarray, za: float, b: np.ndarray, zb: float, flip: bool) -> None:
        base = len(verts)
        verts.extend((x, y, za) for x, y in a)
        verts.extend((x, y, zb) for x, y in b)
        for i in range(m):
            j = (i + 1) % m
            a0, a1, b0, b1 = base + i, base + j, base + m + i, base + m + j
            tri = [(a0, a1, b1), (a0, b1, b0)]
            faces.extend((t[0], t[2], t[1]) if flip else t for t in tri)

    add_strip(outer, z1, inner, z1, flip=False)  # top annulus, normal +z
    add_strip(outer, z0, inner, z0, flip=True)  # bottom annulus, normal -z
    add_strip(outer, z0, outer, z1, flip=False)  # outer wall
    add_strip(inner, z0, inner, z1, flip=True)  # inner wall (faces the bore)
    return np.asarray(verts, dtype=np.float64), np.asarray(faces, dtype=np.int32)


def _circle_like(points: np.ndarray, radius: float) -> np.ndarray:
    """Points on a circle at the same angles as ``points`` (so two rings can be stitched)."""
    ang = np.arctan2(points[:, 1], points[:, 0])
    return np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=1)


def gear_visual_mesh(
    tip_radius: float, root_radius: float, teeth: int, bore_radius: float, thickness: float
) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) and triangles (F, 3) of the toothed disc with its bore."""
    outline = gear_outline(tip_radius, root_radius, teeth)
    return _prism_between(outline, _circle_like(outline, bore_radius), 0.0, thickness)


def tube_mesh(
    r_out: float, r_in: float, z0: float, z1: float, segments: int = 48
) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of a hollow cylinder (the hub)."""
    ang = np.linspace(0, 2 * math.pi, segments, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    return _prism_between(r_out * ring, r_in * ring, z0, z1)
