"""Episode seeds with one purpose each: training, development, and a sealed test split.

A seed picks a simulated scene (where the parts lie, the table spots, the disturbances, the camera's
noise). A number measured on the seeds it was tuned on is partly a tuned number, so the seed space is
split three ways:

| split | seeds | what uses it |
|---|---|---|
| ``train`` | 0-99999 | demonstrations (`skillpoint collect`), the learned pointer's training scenes |
| ``dev`` | 100000-499999 | development: `run`'s default seed, the benches' defaults, tests, debugging |
| ``test`` | 500000-999999 | sealed: only the final tables, asked for by name (``--split test``) |

The benches refuse a test seed unless the split is named (`check_range`), and every bench and run
says which split its seeds are from (`split_of`).
"""

from __future__ import annotations

from typing import Literal

from skillpoint.errors import ConfigError

Split = Literal["train", "dev", "test"]
SPLITS: dict[Split, range] = {
    "train": range(0, 100_000),
    "dev": range(100_000, 500_000),
    "test": range(500_000, 1_000_000),
}
DEV_SEED = SPLITS["dev"].start
"""The first development seed: `run`'s default episode and the benches' first seed."""


def split_of(seed: int) -> Split | None:
    """The split ``seed`` belongs to, or None outside every split (negative, or >= 1000000)."""
    for name, seeds in SPLITS.items():
        if seed in seeds:
            return name
    return None


def start_of(split: Split) -> int:
    """The first seed of ``split``."""
    if split not in SPLITS:
        raise ConfigError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
    return SPLITS[split].start


def check_range(first: int, count: int, split: Split) -> None:
    """Refuse seeds ``first`` .. ``first + count - 1`` unless all lie in ``split``.

    So a bench reaches the sealed test split only when asked for it by name, and a test bench never
    runs on a training scene.
    """
    seeds = SPLITS.get(split)
    if seeds is None:
        raise ConfigError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
    last = first + count - 1
    if first in seeds and last in seeds:
        return
    where = ", ".join(f"{s}: {split_of(s) or 'no split'}" for s in dict.fromkeys((first, last)))
    hint = " (the sealed test split: name it with --split test)" if split_of(last) == "test" else ""
    raise ConfigError(
        f"seeds {first}..{last} are not all in the {split} split "
        f"({seeds.start}-{seeds.stop - 1}); {where}{hint}"
    )
