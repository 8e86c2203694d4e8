"""Goal and object images from files: a real cell photographs them once (and may capture the goal's depth).

`load_photos` reads them and checks them against the camera before anything moves; `robot.WithCell`
puts them (and a cell file) in front of any `Robot`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skillpoint.errors import ConfigError


@dataclass(frozen=True, eq=False)
class Photos:
    """Stage-1 images taken once for the task, instead of the robot's own.

    Attributes:
        object: (H, W, 3) uint8 the parts alone, or None (the robot's).
        goal: (H, W, 3) uint8 the assembled cell from the scene camera, or None (the robot's).
        goal_depth: (H, W) float32 metric planar depth of the goal, same camera, or None.
    """

    object: np.ndarray | None = None
    goal: np.ndarray | None = None
    goal_depth: np.ndarray | None = None


def load_image(path: str | Path, what: str) -> np.ndarray:
    """An RGB photo as (H, W, 3) uint8.

    Raises:
        ConfigError: missing, unreadable or not an image; the message names the file.
    """
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    try:
        with Image.open(path) as img:
            return np.asarray(img.convert("RGB"), dtype=np.uint8).copy()
    except FileNotFoundError:
        raise ConfigError(f"the {what} image {path} does not exist") from None
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise ConfigError(f"the {what} image {path} is not a readable image: {exc}") from None


def load_depth(path: str | Path) -> np.ndarray:
    """A depth map: ``.npy`` float metres, or a 16-bit PNG in millimetres (RealSense's convention).

    Raises:
        ConfigError: missing, unreadable, or not a 2-D depth map of finite non-negative values.
    """
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    try:
        if path.suffix == ".npy":
            depth = np.load(path, allow_pickle=False).astype(np.float32)
        else:
            with Image.open(path) as img:
                if img.mode not in ("I;16", "I;16B", "I"):
                    raise ConfigError(
                        f"the goal depth {path} is a {img.mode} image; give a 16-bit PNG in millimetres "
                        "or a .npy of metres"
                    )
                depth = np.asarray(img, dtype=np.float32) / 1000.0
    except FileNotFoundError:
        raise ConfigError(f"the goal depth {path} does not exist") from None
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise ConfigError(f"the goal depth {path} is not a readable depth map: {exc}") from None
    if depth.ndim != 2 or not np.isfinite(depth).all() or (depth < 0).any():
        raise ConfigError(f"the goal depth {path} must be a 2-D map of finite, non-negative metres")
    return depth


def load_photos(
    object_image: str | Path | None = None,
    goal_image: str | Path | None = None,
    goal_depth: str | Path | None = None,
    size: tuple[int, int] | None = None,
) -> Photos:
    """Read the photos given, each checked against the scene camera's image size.

    Args:
        object_image: the parts alone.
        goal_image: the assembled cell, from the scene camera.
        goal_depth: the goal's depth (same camera).
        size: (width, height) the camera's images have; None: not checked.

    Raises:
        ConfigError: a file is missing or unreadable, or its size is not the camera's.
    """
    photos = Photos(
        object=load_image(object_image, "object") if object_image else None,
        goal=load_image(goal_image, "goal") if goal_image else None,
        goal_depth=load_depth(goal_depth) if goal_depth else None,
    )
    if size is not None:
        w, h = size
        for name, array, path in (
            ("object image", photos.object, object_image),
            ("goal image", photos.goal, goal_image),
            ("goal depth", photos.goal_depth, goal_depth),
        ):
            if array is not None and array.shape[:2] != (h, w):
                raise ConfigError(
                    f"the {name} {path} is {array.shape[1]}x{array.shape[0]}, the scene camera's images "
                    f"are {w}x{h}; photograph it with the scene camera at that size"
                )
    return photos
