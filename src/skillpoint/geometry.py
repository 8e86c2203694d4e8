"""Pinhole camera model in MuJoCo's conventions, and pixel <-> world projection (numpy only).

MuJoCo cameras look along their local -Z axis with +Y up and +X right; rendered images have row 0 at
the top. Depth images are metric *planar* depth (distance along the optical axis, not along the ray).
With a vertical field of view ``fovy`` and an image of H rows and W columns::

    f  = (H / 2) / tan(fovy / 2)          # the same focal length in x and y (square pixels)
    cx = (W - 1) / 2,  cy = (H - 1) / 2   # pixel centres sit at integer coordinates

A camera-frame point (x, y, z) with z < 0 in front of the camera projects to
``u = cx + f * x / d``, ``v = cy - f * y / d`` where ``d = -z`` is its planar depth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True, eq=False)
class CameraModel:
    """Intrinsics and extrinsics of one camera.

    Attributes:
        name: camera name in the scene.
        width: image width in pixels.
        height: image height in pixels.
        fovy_deg: vertical field of view in degrees.
        position: (3,) camera centre in world coordinates, metres.
        rotation: (3, 3) world-from-camera rotation; its columns are the camera's x, y, z axes in the
            world frame (MuJoCo's ``cam_xmat`` reshaped to 3x3).
    """

    name: str
    width: int
    height: int
    fovy_deg: float
    position: np.ndarray
    rotation: np.ndarray

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if not 0.0 < self.fovy_deg < 180.0:
            raise ValueError(f"fovy_deg must be in (0, 180), got {self.fovy_deg}")
        object.__setattr__(self, "position", np.asarray(self.position, dtype=np.float64).reshape(3))
        object.__setattr__(self, "rotation", np.asarray(self.rotation, dtype=np.float64).reshape(3, 3))

    @property
    def focal_px(self) -> float:
        """Focal length in pixels (identical in x and y)."""
        return (self.height / 2.0) / math.tan(math.radians(self.fovy_deg) / 2.0)

    @property
    def principal_point(self) -> tuple[float, float]:
        """(cx, cy) in pixels."""
        return (self.width - 1) / 2.0, (self.height - 1) / 2.0

    @property
    def intrinsics(self) -> np.ndarray:
        """(3, 3) matrix K in the usual computer-vision convention (+v down, camera looks along +z)."""
        f = self.focal_px
        cx, cy = self.principal_point
        return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])

    def world_to_pixel(self, points_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points to pixels.

        Args:
            points_w: (N, 3) or (3,) world points in metres.

        Returns:
            uv: (N, 2) pixel coordinates (u right, v down), and depth: (N,) planar depth in metres
            (positive in front of the camera).
        """
        pts = np.atleast_2d(np.asarray(points_w, dtype=np.float64))  # (N, 3)
        cam = (pts - self.position) @ self.rotation  # (N, 3) in the camera frame
        depth = -cam[:, 2]  # (N,)
        f = self.focal_px
        cx, cy = self.principal_point
        with np.errstate(divide="ignore", invalid="ignore"):
            u = cx + f * cam[:, 0] / depth
            v = cy - f * cam[:, 1] / depth
        return np.stack([u, v], axis=1), depth

    def pixel_to_world(self, uv: np.ndarray, depth: np.ndarray | float) -> np.ndarray:
        """Back-project pixels with their planar depth to world points.

        Args:
            uv: (N, 2) or (2,) pixel coordinates.
            depth: (N,) or scalar planar depth in metres, as read from a MuJoCo depth image.

        Returns:
            (N, 3) world points in metres.
        """
        uv = np.atleast_2d(np.asarray(uv, dtype=np.float64))  # (N, 2)
        d = np.broadcast_to(np.asarray(depth, dtype=np.float64), (uv.shape[0],))  # (N,)
        f = self.focal_px
        cx, cy = self.principal_point
        cam = np.stack([(uv[:, 0] - cx) * d / f, -(uv[:, 1] - cy) * d / f, -d], axis=1)  # (N, 3)
        return cam @ self.rotation.T + self.position

    def contains(self, u: float, v: float) -> bool:
        """Whether a pixel coordinate lies inside the image (pixel centres 0..W-1, with half-pixel edges)."""
        return -0.5 <= u <= self.width - 0.5 and -0.5 <= v <= self.height - 0.5

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form (for scene.json and traces)."""
        return {
            "name": self.name,
            "width": self.width,
            "height": self.height,
            "fovy_deg": self.fovy_deg,
            "position": self.position.tolist(),
            "rotation": self.rotation.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CameraModel:
        """Inverse of `to_dict`."""
        return cls(
            name=str(data["name"]),
            width=int(data["width"]),
            height=int(data["height"]),
            fovy_deg=float(data["fovy_deg"]),
            position=np.asarray(data["position"], dtype=np.float64),
            rotation=np.asarray(data["rotation"], dtype=np.float64),
        )

    def resized(self, width: int, height: int) -> CameraModel:
        """The same camera rendering at another resolution (same vertical field of view)."""
        return CameraModel(self.name, width, height, self.fovy_deg, self.position, self.rotation)


def surface_depth(depth: np.ndarray, u: float, v: float, window: int = 6, percentile: float = 10.0) -> float:
    """Depth of the top surface under a marker: a low percentile of the valid depths in a small window.

    A marker sits on an object's centre, which for a gear is its bore: the pixel itself may look
    through the hole to the table. The nearest surfaces around it (a low percentile of depth) are
    the part's top face, which is what a motion target needs.

    Args:
        depth: (H, W) metric planar depth image.
        u: column (may be fractional).
        v: row (may be fractional).
        window: half-size of the square window in pixels.
        percentile: which percentile of the window's depths to return (0 = nearest).
    """
    h, w = depth.shape
    iu, iv = round(u), round(v)
    if not (0 <= iu < w and 0 <= iv < h):
        raise ValueError(f"pixel ({u:.1f}, {v:.1f}) is outside the {w}x{h} depth image")
    patch = depth[max(0, iv - window) : iv + window + 1, max(0, iu - window) : iu + window + 1]
    vals = patch[np.isfinite(patch) & (patch > 0)]
    if vals.size == 0:
        raise ValueError(f"no valid depth around pixel ({u:.1f}, {v:.1f})")
    return float(np.percentile(vals, percentile))
