"""Job targets for `skillpoint.parallel` tests: instant jobs, one of which can kill its worker."""

from __future__ import annotations

import os
import time
from pathlib import Path


def echo_or_die(
    key: str, die: str, attempts: str, wait_for: str = "", linger_s: float = 0.0
) -> dict[str, str]:
    """Append ``key`` to the file ``attempts``, then return ``{"key": key}``, or, when ``key == die``,
    end this process at once (``os._exit``: no exception, no clean-up, as a segfault or the OOM
    killer would).

    ``wait_for``: first wait (up to 30 s) until that key is in ``attempts`` (another job has started);
    ``linger_s``: then, on the key's first attempt only, sleep this long before returning (so the job
    is still running when a sibling kills its worker, however slowly a loaded machine notices; its
    rerun in a fresh worker returns at once). Together they make which jobs are in flight at the crash
    certain.
    """
    path = Path(attempts)
    with path.open("a", encoding="utf-8") as f:
        f.write(key + "\n")
    deadline = time.monotonic() + 30.0
    while wait_for and wait_for not in path.read_text().split() and time.monotonic() < deadline:
        time.sleep(0.01)
    if key == die:
        os._exit(1)
    if path.read_text().split().count(key) == 1:
        time.sleep(linger_s)
    return {"key": key}


def torch_threads() -> dict[str, int]:
    """The number of torch threads the job runs on."""
    import torch

    return {"threads": torch.get_num_threads()}
