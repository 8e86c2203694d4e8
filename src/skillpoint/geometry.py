"""Pinhole camera model in MuJoCo's conventions, and pixel <-> world projection (numpy only).

MuJoCo cameras look along their local -Z axis with +Y up and +X right; rendered images have row 0 at
the top. Depth images are metric *planar* depth (distance along the optical axis, not along the ray).
A simulated camera is given by its vertical field of view ``fovy`` on an image of H rows and W
columns::

    f  = (H / 2) / tan(fovy / 2)          # the same focal length in x and y (square pixels)
    cx = (W - 1) / 2,  cy = (H - 1) / 2   # pixel centres sit at integer coordinates

A real camera's calibration gives ``fx, fy, cx, cy`` and, optionally, OpenCV's distortion
coefficients ``(k1, k2, p1, p2[, k3])`` (Brown-Conrady); then those are used instead. A camera-frame
point (x, y, z) with z < 0 in front of the camera, at planar depth ``d = -z``, has normalised
coordinates ``(x / d, -y / d)``, distorted, then ``u = cx + fx * xn``, ``v = cy + fy * yn``.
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
        fx: focal length in x, pixels (None: from ``fovy_deg``).
        fy: focal length in y, pixels (None: from ``fovy_deg``).
        cx: principal point's column (None: the image centre).
        cy: principal point's row (None: the image centre).
        distortion: OpenCV's ``(k1, k2, p1, p2[, k3])``; empty: none.
    """

    name: str
    width: int
    height: int
    fovy_deg: float
    position: np.ndarray
    rotation: np.ndarray
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    distortion: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if not 0.0 < self.fovy_deg < 180.0:
            raise ValueError(f"fovy_deg must be in (0, 180), got {self.fovy_deg}")
        for name in ("fx", "fy"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number of pixels, got {value}")
        if len(self.distortion) not in (0, 4, 5):
            raise ValueError(
                f"distortion is OpenCV's (k1, k2, p1, p2[, k3]), got {len(self.distortion)} values"
            )
        object.__setattr__(self, "position", np.asarray(self.position, dtype=np.float64).reshape(3))
        object.__setattr__(self, "rotation", np.asarray(self.rotation, dtype=np.float64).reshape(3, 3))
        object.__setattr__(self, "distortion", tuple(float(k) for k in self.distortion))

    @classmethod
    def pinhole(
        cls,
        name: str,
        width: int,
        height: int,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        position: np.ndarray,
        rotation: np.ndarray,
        distortion: tuple[float, ...] = (),
    ) -> CameraModel:
        """A calibrated camera: ``fx fy cx cy`` (and distortion) from its calibration."""
        fovy = 2 * math.degrees(math.atan((height / 2.0) / fy))
        return cls(name, width, height, fovy, position, rotation, fx, fy, cx, cy, tuple(distortion))

    @property
    def focal_px(self) -> float:
        """Focal length in pixels (the mean of fx and fy for a calibrated camera)."""
        return (self.focal_xy[0] + self.focal_xy[1]) / 2

    @property
    def focal_xy(self) -> tuple[float, float]:
        """(fx, fy) in pixels."""
        f = (self.height / 2.0) / math.tan(math.radians(self.fovy_deg) / 2.0)
        return (self.fx if self.fx is not None else f, self.fy if self.fy is not None else f)

    @property
    def principal_point(self) -> tuple[float, float]:
        """(cx, cy) in pixels."""
        cx = self.cx if self.cx is not None else (self.width - 1) / 2.0
        cy = self.cy if self.cy is not None else (self.height - 1) / 2.0
        return cx, cy

    @property
    def intrinsics(self) -> np.ndarray:
        """(3, 3) matrix K in the usual computer-vision convention (+v down, camera looks along +z)."""
        fx, fy = self.focal_xy
        cx, cy = self.principal_point
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    def _distort(self, xn: np.ndarray, yn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Apply Brown-Conrady distortion to normalised coordinates (+y down)."""
        if not self.distortion:
            return xn, yn
        k1, k2, p1, p2, *rest = self.distortion
        k3 = rest[0] if rest else 0.0
        r2 = xn * xn + yn * yn
        radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
        xd = xn * radial + 2 * p1 * xn * yn + p2 * (r2 + 2 * xn * xn)
        yd = yn * radial + p1 * (r2 + 2 * yn * yn) + 2 * p2 * xn * yn
        return xd, yd

    def _undistort(
        self, xd: np.ndarray, yd: np.ndarray, iterations: int = 8
    ) -> tuple[np.ndarray, np.ndarray]:
        """Invert `_distort` by fixed-point iteration (OpenCV's ``undistortPoints``, enough for k < 0.5)."""
        if not self.distortion:
            return xd, yd
        xn, yn = xd.copy(), yd.copy()
        for _ in range(iterations):
            x2, y2 = self._distort(xn, yn)
            xn, yn = xn - (x2 - xd), yn - (y2 - yd)
        return xn, yn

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
        fx, fy = self.focal_xy
        cx, cy = self.principal_point
        with np.errstate(divide="ignore", invalid="ignore"):
            xn, yn = self._distort(cam[:, 0] / depth, -cam[:, 1] / depth)  # normalised, +y down
            u = cx + fx * xn
            v = cy + fy * yn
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
        fx, fy = self.focal_xy
        cx, cy = self.principal_point
        xn, yn = self._undistort((uv[:, 0] - cx) / fx, (uv[:, 1] - cy) / fy)  # normalised, +y down
        cam = np.stack([xn * d, -yn * d, -d], axis=1)  # (N, 3)
        return cam @ self.rotation.T + self.position

    def contains(self, u: float, v: float) -> bool:
        """Whether a pixel coordinate lies inside the image (pixel centres 0..W-1, with half-pixel edges)."""
        return -0.5 <= u <= self.width - 0.5 and -0.5 <= v <= self.height - 0.5

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form (for scene.json, traces and cell files)."""
        out: dict[str, Any] = {
            "name": self.name,
            "width": self.width,
            "height": self.height,
            "fovy_deg": self.fovy_deg,
            "position": self.position.tolist(),
            "rotation": self.rotation.tolist(),
        }
        for key in ("fx", "fy", "cx", "cy"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        if self.distortion:
            out["distortion"] = list(self.distortion)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CameraModel:
        """Inverse of `to_dict` (a calibration without ``fovy_deg`` gets it from ``fy``)."""
        optional = {k: float(data[k]) for k in ("fx", "fy", "cx", "cy") if data.get(k) is not None}
        fovy = data.get("fovy_deg")
        if fovy is None:
            if "fy" not in optional:
                raise KeyError("fovy_deg (or fx, fy, cx, cy)")
            fovy = 2 * math.degrees(math.atan((int(data["height"]) / 2.0) / optional["fy"]))
        return cls(
            name=str(data["name"]),
            width=int(data["width"]),
            height=int(data["height"]),
            fovy_deg=float(fovy),
            position=np.asarray(data["position"], dtype=np.float64),
            rotation=np.asarray(data["rotation"], dtype=np.float64),
            distortion=tuple(float(k) for k in data.get("distortion", ())),
            **optional,
        )

    def resized(self, width: int, height: int) -> CameraModel:
        """The same camera rendering at another resolution (intrinsics scaled with the image)."""
        if self.fx is None and self.cx is None:
            return CameraModel(self.name, width, height, self.fovy_deg, self.position, self.rotation)
        sx, sy = width / self.width, height / self.height
        (fx, fy), (cx, cy) = self.focal_xy, self.principal_point
        return CameraModel(
            self.name,
            width,
            height,
            self.fovy_deg,
            self.position,
            self.rotation,
            fx * sx,
            fy * sy,
            (cx + 0.5) * sx - 0.5,
            (cy + 0.5) * sy - 0.5,
            self.distortion,
        )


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


def fuse_depth(frames: list[np.ndarray]) -> np.ndarray:
    """(H, W) float32: the per-pixel median of the frames' valid depths; 0 where most have none."""
    stack = np.stack([np.asarray(f, np.float32) for f in frames])  # (N, H, W)
    valid = np.isfinite(stack) & (stack > 0)
    if len(frames) == 1:
        return np.where(valid[0], stack[0], 0.0).astype(np.float32)
    # the median of the valid values: holes sort last (inf), the middle of the valid ones is taken
    keyed = np.sort(np.where(valid, stack, np.inf), axis=0)
    count = valid.sum(axis=0)
    lo = np.clip((count - 1) // 2, 0, len(frames) - 1)
    hi = np.clip(count // 2, 0, len(frames) - 1)
    rows, cols = np.indices(count.shape)
    median = (keyed[lo, rows, cols] + keyed[hi, rows, cols]) / 2
    return np.where(2 * count > len(frames), median, 0.0).astype(np.float32)
