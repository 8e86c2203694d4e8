"""A checkpoint's two files, ``model.safetensors`` and ``config.json``, written so neither is torn.

The Diffusion Policy (`skillpoint.policy.checkpoint`) and the learned pointer
(`skillpoint.perception.learned_pointer`) keep their weights and their JSON description side by side
in one directory; both write them here.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

WEIGHTS_NAME = "model.safetensors"
CONFIG_NAME = "config.json"


def write_checkpoint_files(
    directory: str | Path,
    tensors: Mapping[str, Any],
    meta: Mapping[str, Any],
    fmt: str,
    json_default: Callable[[Any], Any] | None = None,
) -> Path:
    """Write ``tensors`` to ``model.safetensors`` and ``meta`` to ``config.json`` in ``directory``.

    Both go to temporary names first and are renamed into place, so an interrupted write leaves the
    previous checkpoint's files or none, never a torn one.

    Args:
        directory: created if needed; existing checkpoint files in it are replaced.
        tensors: name -> CPU tensor (contiguous).
        meta: JSON-ready description.
        fmt: the ``format`` written into the safetensors metadata.
        json_default: ``json.dumps``'s ``default`` for values JSON does not know.

    Returns:
        The directory.
    """
    from safetensors.torch import save_file  # torch only when a checkpoint is written

    root = Path(directory)
    root.mkdir(parents=True, exist_ok=True)
    tmp_weights, tmp_config = root / f".{WEIGHTS_NAME}.tmp", root / f".{CONFIG_NAME}.tmp"
    save_file(dict(tensors), str(tmp_weights), metadata={"format": fmt})
    tmp_config.write_text(json.dumps(meta, indent=2, default=json_default) + "\n", encoding="utf-8")
    os.replace(tmp_weights, root / WEIGHTS_NAME)
    os.replace(tmp_config, root / CONFIG_NAME)
    return root
