"""Job targets for `skillpoint.parallel` tests: instant jobs, one of which can kill its worker."""

from __future__ import annotations

import os
from pathlib import Path


def echo_or_die(key: str, die: str, attempts: str) -> dict[str, str]:
    """Append ``key`` to the file ``attempts``, then return ``{"key": key}``, or, when ``key == die``,
    end this process at once (``os._exit``: no exception, no clean-up, as a segfault or the OOM
    killer would)."""
    with Path(attempts).open("a", encoding="utf-8") as f:
        f.write(key + "\n")
    if key == die:
        os._exit(1)
    return {"key": key}


def torch_threads() -> dict[str, int]:
    """The number of torch threads the job runs on."""
    import torch

    return {"threads": torch.get_num_threads()}
