"""What an RGB-D camera gets wrong, as data: its stated depth noise and the error of its calibration.

A `DepthNoise` is a camera's noise as its vendor states it (a `[camera.noise]` table of a cell file,
or one of `PROFILES`). The loop reads it to set its perception's tolerances
(`skillpoint.perception.tolerances`); the simulator applies it to the images it renders
(`skillpoint.sim.rgbd`). A `CalibrationError` is how far the camera model the loop is given is from
the camera that took the image (a hand-eye calibration's error): only the simulator applies it, the
loop must find and absorb it (`skillpoint.perception.calibration`).

The profiles' numbers and where they come from are in docs/SIM.md ("The camera model").
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from skillpoint.errors import ConfigError


@dataclass(frozen=True)
class DepthNoise:
    """One RGB-D camera's errors (every field 0: an exact camera, the simulator's own).

    Attributes:
        name: the profile's name (``ideal``, ``d435``, ``d405``, or a cell's own).
        sigma_1m_m: axial (depth) RMS noise at 1 m, metres; a stereo camera's grows with the square of
            the distance: sigma(z) = sigma_1m_m * z^2 (z in m).
        correlation_px: the noise's spatial correlation length, pixels (the stereo matcher's window
            smooths it): neighbouring pixels err together, so averaging pixels helps less.
        unit_m: the depth unit, metres (librealsense's depth scale): depths are multiples of it.
        hole_fraction: share of pixels with no depth (0 m) in random blobs (low texture, IR glare).
        hole_blob_px: the blobs' typical diameter, pixels.
        baseline_m: the stereo baseline, metres: the background just beside a nearer edge is seen by
            one imager only and has no depth (the occlusion shadow); 0: none.
        flying_fraction: share of depth-edge pixels that read a depth between the two sides of the edge
            (flying pixels).
        dark_level: RGB luminance (0-1) below which a surface may have no depth.
        dark_hole_p: the chance a pixel that dark has none.
        specular_level: RGB luminance (0-1) above which a surface is a specular highlight.
        specular_hole_p: the chance a highlight pixel has no depth.
        rgb_sigma: colour image read noise, 8-bit levels (RMS).
        exposure_spread: the colour image's gain is drawn once per episode in 1 +- this.
        min_z_m: nearer than this the camera reports no depth.
        max_z_m: farther than this the camera reports no depth.
    """

    name: str = "ideal"
    sigma_1m_m: float = 0.0
    correlation_px: float = 0.0
    unit_m: float = 0.0
    hole_fraction: float = 0.0
    hole_blob_px: float = 0.0
    baseline_m: float = 0.0
    flying_fraction: float = 0.0
    dark_level: float = 0.0
    dark_hole_p: float = 0.0
    specular_level: float = 1.0
    specular_hole_p: float = 0.0
    rgb_sigma: float = 0.0
    exposure_spread: float = 0.0
    min_z_m: float = 0.0
    max_z_m: float = 10.0

    def __post_init__(self) -> None:
        unit_fractions = ("hole_fraction", "flying_fraction", "dark_level", "dark_hole_p")
        unit_fractions += ("specular_level", "specular_hole_p", "exposure_spread")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "name":
                continue
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ConfigError(
                    f"camera noise {self.name!r}: {f.name} must be a number >= 0, got {value!r}"
                )
            if f.name in unit_fractions and value > 1:
                raise ConfigError(f"camera noise {self.name!r}: {f.name} must be in [0, 1], got {value}")
        if self.sigma_1m_m > 0.05 or self.unit_m > 0.01:
            raise ConfigError(
                f"camera noise {self.name!r}: sigma_1m_m {self.sigma_1m_m} m or unit_m {self.unit_m} m is "
                "not a depth camera's (metres, not millimetres?)"
            )
        if self.min_z_m >= self.max_z_m:
            raise ConfigError(f"camera noise {self.name!r}: min_z_m must be below max_z_m")

    @property
    def exact(self) -> bool:
        """No error at all (the simulator's own camera)."""
        return all(getattr(self, f.name) == getattr(IDEAL, f.name) for f in fields(self) if f.name != "name")

    def sigma_at(self, z_m: float) -> float:
        """The depth RMS noise at distance ``z_m``, metres (quantisation included, as a uniform error)."""
        return math.hypot(self.sigma_1m_m * z_m**2, self.unit_m / math.sqrt(12))

    def to_dict(self) -> dict[str, Any]:
        """TOML-ready form (a cell file's ``[camera.noise]`` table)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DepthNoise:
        """Inverse of `to_dict`: a ``[camera.noise]`` table, or ``{profile = "d435"}`` plus overrides."""
        data = dict(data)
        base = profile(str(data.pop("profile"))) if "profile" in data else IDEAL
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"camera noise: unknown field(s) {unknown}; known: profile, {', '.join(known)}")
        overrides = {k: v for k, v in data.items() if k != "name" and v != getattr(base, k)}
        if "name" not in data and overrides:  # a table row must not call a changed camera by its base
            data["name"] = f"{base.name}-custom" if base is not IDEAL else "custom"
        merged = {**asdict(base), **data}
        try:
            return cls(
                name=str(merged.pop("name")),
                **{k: float(v) for k, v in merged.items()},
            )
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"camera noise: a malformed field: {exc}") from None


IDEAL = DepthNoise()
"""The simulator's exact camera."""

D435 = DepthNoise(
    name="d435",
    # RMS = z^2 * subpixel / (focal_px * baseline): 0.08 px subpixel, 50 mm baseline, 430 px focal at
    # 848x480 (87 deg HFOV): 3.7 mm at 1 m, 1.8 mm at 0.7 m
    sigma_1m_m=0.0037,
    correlation_px=1.5,
    unit_m=0.001,  # librealsense's default depth scale
    hole_fraction=0.01,  # the datasheet's fill rate: >= 99 %
    hole_blob_px=6.0,
    baseline_m=0.050,
    flying_fraction=0.3,
    dark_level=0.08,
    dark_hole_p=0.3,
    specular_level=0.97,
    specular_hole_p=0.5,
    rgb_sigma=2.0,
    exposure_spread=0.1,
    min_z_m=0.28,  # min-Z at 848x480
    max_z_m=3.0,
)
"""Intel RealSense D435/D435i (docs/SIM.md names the datasheet figures)."""

D405 = replace(
    D435,  # the same matcher, holes and colour sensor; a shorter baseline, finer depth unit, closer range
    name="d405",
    # 18 mm baseline, 650 px focal at 1280x720: 6.8 mm at 1 m (a close-range camera: 0.07-0.5 m)
    sigma_1m_m=0.0068,
    unit_m=0.0001,  # the D405's default depth scale: 0.1 mm
    baseline_m=0.018,
    min_z_m=0.07,
    max_z_m=1.0,
)
"""Intel RealSense D405 (docs/SIM.md)."""

CAMERA_WHERE_SERVED = (
    "a served simulator's camera is set where it is served (skillpoint robot serve --sim --camera NAME "
    "--calib-error MM,DEG); leave out --camera and --calib-error with --robot"
)
"""The refusal of a camera option for a served robot."""

PROFILES: dict[str, DepthNoise] = {p.name: p for p in (IDEAL, D435, D405)}
"""Name -> camera profile (``--camera``)."""


def profile(name: str) -> DepthNoise:
    """The named camera profile; a `ConfigError` listing them otherwise."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ConfigError(f"unknown camera profile {name!r}; known: {', '.join(PROFILES)}") from None


@dataclass(frozen=True)
class CalibrationError:
    """How far the camera model the loop is given is from the camera that took the images.

    The direction of each error is drawn per episode (`skillpoint.sim.rgbd`); its size is fixed here.

    Attributes:
        translation_m: the given camera centre is this far from the true one, metres.
        rotation_deg: the given camera is turned this much about an axis through its centre, degrees.
    """

    translation_m: float = 0.0
    rotation_deg: float = 0.0

    def __post_init__(self) -> None:
        if not (0 <= self.translation_m <= 0.05 and 0 <= self.rotation_deg <= 5):
            raise ConfigError(
                f"calibration error must be in [0, 50] mm and [0, 5] deg, got {self.translation_m * 1000:g} "
                f"mm, {self.rotation_deg:g} deg"
            )

    @property
    def none(self) -> bool:
        """An exact calibration."""
        return self.translation_m == 0 and self.rotation_deg == 0

    @classmethod
    def parse(cls, text: str | None) -> CalibrationError:
        """``MM,DEG`` (``2,0.3``) -> the error; None or ``0`` -> none."""
        if text is None or text.strip() in ("", "0", "none"):
            return cls()
        try:
            mm, deg = (float(v) for v in text.split(","))
        except ValueError:
            raise ConfigError(f"--calib-error is MM,DEG (e.g. 2,0.3), got {text!r}") from None
        return cls(mm / 1000, deg)

    def label(self) -> str:
        """``calib 2 mm/0.3 deg``, or '' for none."""
        return "" if self.none else f"calib {self.translation_m * 1000:g} mm/{self.rotation_deg:g}°"


@dataclass(frozen=True)
class CameraSetup:
    """The simulated scene camera: its noise profile and the error of the camera model the loop gets.

    Attributes:
        noise: the profile the simulator renders with.
        calibration: the error of the camera model it reports.
    """

    noise: DepthNoise = IDEAL
    calibration: CalibrationError = field(default_factory=CalibrationError)

    @classmethod
    def parse(cls, camera: str = "ideal", calib_error: str | None = None) -> CameraSetup:
        """From ``--camera NAME`` and ``--calib-error MM,DEG``."""
        return cls(profile(camera), CalibrationError.parse(calib_error))

    @property
    def ideal(self) -> bool:
        """The exact camera, exactly calibrated."""
        return self.noise.exact and self.calibration.none

    def label(self) -> str:
        """``ideal``, ``d435``, ``d435 + calib 2 mm/0.3°`` (what a table row says of its camera)."""
        calib = self.calibration.label()
        return self.noise.name + (f" + {calib}" if calib else "")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (run.json, results.json)."""
        return {
            "profile": self.noise.name,
            "calib_error_mm": self.calibration.translation_m * 1000,
            "calib_error_deg": self.calibration.rotation_deg,
            "label": self.label(),
        }
