"""The simulated RGB-D camera: a rendered image made to look like a stereo depth camera's.

`RGBDCamera` applies a `skillpoint.sensor.DepthNoise` to the exact depth and colour the renderer
gives, and a `skillpoint.sensor.CalibrationError` to the camera model reported with them. Every
frame draws new noise from the episode's generator (seeded by the episode's seed), so two captures
of one state differ as a real camera's do, and an episode repeats exactly for its seed.

The depth, in this order (what a D4xx stereo camera does, simplified):

1. **occlusion shadow**: a background pixel that a nearer surface to its left hides from the right
   imager has no depth (the stereo baseline sets how wide the shadow is);
2. **flying pixels**: a share of the pixels on a depth edge read a depth between its two sides;
3. **noise**: Gaussian, sigma(z) = sigma_1m * z^2, spatially correlated over the matcher's window;
4. **quantisation** to the depth unit;
5. **holes** (0 m, as librealsense reports them): random blobs, dark and specular surfaces (read from
   the colour image), and whatever is outside the camera's depth range.

The colour image gets a per-episode exposure gain and read noise. A hole is 0.0 in the returned
depth; nothing else is.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from skillpoint.geometry import CameraModel
from skillpoint.sensor import CameraSetup


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` radians about unit ``axis`` (Rodrigues)."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


class RGBDCamera:
    """One episode's simulated camera (see the module docstring).

    Args:
        setup: the noise profile and the calibration error.
        seed: the episode's seed (None: fresh entropy).
    """

    def __init__(self, setup: CameraSetup, seed: int | None) -> None:
        self.setup = setup
        self.rng = np.random.default_rng(None if seed is None else [int(seed), 0x5CA3])
        calib = setup.calibration
        # the directions of this episode's calibration error, and its exposure gain
        self._offset = calib.translation_m * _unit(self.rng)
        self._turn = _rotation(_unit(self.rng), math.radians(calib.rotation_deg))
        self._gain = 1.0 + setup.noise.exposure_spread * (2 * self.rng.random() - 1)

    @property
    def ideal(self) -> bool:
        """Nothing is changed: images and camera come out as rendered."""
        return self.setup.ideal

    def camera(self, true: CameraModel) -> CameraModel:
        """The camera model the loop is given: the true one moved by the calibration error."""
        if self.setup.calibration.none:
            return true
        return replace(true, position=true.position + self._offset, rotation=self._turn @ true.rotation)

    def rgb(self, image: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8: the rendered colour with this episode's exposure and a frame's read noise."""
        noise = self.setup.noise
        if noise.rgb_sigma == 0 and noise.exposure_spread == 0:
            return image
        out = image.astype(np.float32) * self._gain
        if noise.rgb_sigma > 0:
            out += self.rng.normal(0.0, noise.rgb_sigma, size=image.shape).astype(np.float32)
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)

    def depth(self, depth: np.ndarray, rgb: np.ndarray, camera: CameraModel) -> np.ndarray:
        """(H, W) float32 metres, 0 where there is none: the exact ``depth`` as the camera measures it.

        Args:
            depth: the renderer's exact planar depth.
            rgb: the exact colour image of the same view (dark and specular surfaces lose depth).
            camera: the true camera (its focal length sets the occlusion shadow's width).
        """
        from scipy import ndimage

        noise, rng = self.setup.noise, self.rng
        if noise.exact:
            return depth
        z = depth.astype(np.float64)
        holes = np.zeros(z.shape, bool)
        if noise.baseline_m > 0:
            holes |= _occlusion_shadow(z, camera.focal_xy[0] * noise.baseline_m)
        if noise.flying_fraction > 0:
            z = _flying_pixels(z, noise.flying_fraction, noise.sigma_at(float(np.median(z))), rng)
        if noise.sigma_1m_m > 0:
            white = rng.normal(size=z.shape)
            if noise.correlation_px > 0:  # correlated, each pixel still of unit variance
                white = ndimage.gaussian_filter(white, noise.correlation_px)
                white /= white.std() or 1.0
            z = z + noise.sigma_1m_m * z**2 * white
        if noise.unit_m > 0:
            z = np.rint(z / noise.unit_m) * noise.unit_m
        if noise.hole_fraction > 0:
            holes |= _blobs(z.shape, noise.hole_fraction, noise.hole_blob_px, rng)
        if noise.dark_hole_p > 0 or noise.specular_hole_p > 0:
            luma = rgb[..., :3].astype(np.float32).mean(axis=-1) / 255.0
            draw = rng.random(z.shape)
            holes |= (luma < noise.dark_level) & (draw < noise.dark_hole_p)
            holes |= (luma > noise.specular_level) & (draw < noise.specular_hole_p)
        holes |= (z < noise.min_z_m) | (z > noise.max_z_m) | ~np.isfinite(z)
        return np.where(holes, 0.0, z).astype(np.float32)


def _occlusion_shadow(z: np.ndarray, focal_baseline: float) -> np.ndarray:
    """Pixels the right imager cannot see: a nearer surface up to its disparity to the left hides them.

    With disparity d = f b / z, pixel (v, u) is hidden when some pixel (v, u - s) has a disparity
    larger than its own by at least s. A pixel with no depth (0, not finite) hides nothing.
    """
    seen = np.isfinite(z) & (z > 0)  # nothing rendered there (0 or not finite) hides nothing
    disparity = np.where(seen, focal_baseline / np.where(seen, z, 1.0), 0.0)
    if not seen.any():
        return np.zeros(z.shape, bool)
    reach = int(min(np.ceil(disparity[seen].max() - disparity[seen].min()), 32))
    hidden = np.zeros(z.shape, bool)
    for s in range(1, reach + 1):
        hidden[:, s:] |= disparity[:, :-s] - disparity[:, s:] >= s
    return hidden


def _flying_pixels(z: np.ndarray, fraction: float, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """A ``fraction`` of the pixels beside a depth step read a depth between its two sides."""
    from scipy import ndimage

    near = ndimage.minimum_filter(z, size=3)
    far = ndimage.maximum_filter(z, size=3)
    edge = (far - near) > max(10 * sigma, 0.004)  # a step, not the noise or a slope
    pick = edge & (rng.random(z.shape) < fraction)
    mix = rng.random(z.shape)
    return np.where(pick, near + mix * (far - near), z)


def _blobs(shape: tuple[int, int], fraction: float, size_px: float, rng: np.random.Generator) -> np.ndarray:
    """Random blobs of about ``size_px`` covering about ``fraction`` of the image."""
    from scipy import ndimage

    field = ndimage.gaussian_filter(rng.normal(size=shape), max(size_px / 2, 0.5))
    return field > np.quantile(field, 1.0 - fraction)
