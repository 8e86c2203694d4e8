"""The resume log both benches share: one JSON line per finished trial, appended as it finishes.

`skillpoint bench select` keys its trials by (column, pack, trial index) in ``trials.jsonl``;
`skillpoint bench execute` keys its episodes by (row, seed) in ``episodes.jsonl``. Either way a rerun
into the same output directory opens the log, skips what it holds and runs the rest, so an
interrupted bench continues where it stopped.

What the log promises:

- a record is on disk (written whole, flushed and fsynced) before `TrialLog.append` returns, so a
  crash or Ctrl-C never loses a finished trial;
- a last line cut short by a crash is trimmed from the file when the log is opened (that trial runs
  again), so the next record starts on a line of its own instead of being glued onto the torn one;
- an unreadable line elsewhere is skipped with a warning (that trial runs again);
- a key logged twice counts once (the later record wins).
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any, Generic, TypeVar

from skillpoint.vlm.secrets import scrub_env

log = logging.getLogger(__name__)

K = TypeVar("K", bound=tuple)


class TrialLog(Generic[K]):
    """The append-only log of finished trials: a bench's resume state.

    Args:
        path: the JSON-lines file (created on the first append).
        key: a record's identity, e.g. ``lambda r: (str(r["row"]), int(r["seed"]))``; a line whose
            key cannot be read (a missing field, a wrong type) is skipped.

    Attributes:
        records: key -> record, in the order the keys were first logged.
    """

    def __init__(self, path: Path, key: Callable[[Mapping[str, Any]], K]) -> None:
        self.path = Path(path)
        self.key = key
        self.records: dict[K, dict[str, Any]] = {}
        if not self.path.is_file():
            return
        data = self.path.read_bytes()
        end = data.rfind(b"\n") + 1
        if end < len(data):
            log.warning("%s: dropping a record cut short (%d bytes; it runs again)", path, len(data) - end)
            with self.path.open("r+b") as f:
                f.truncate(end)
                f.flush()
                os.fsync(f.fileno())
        for number, line in enumerate(data[:end].decode("utf-8", errors="replace").splitlines(), 1):
            if not line.strip():
                continue
            try:
                record = json.loads(line)
                self.records[key(record)] = record
            except (ValueError, KeyError, TypeError):
                log.warning("%s:%d: unreadable record skipped (it runs again)", path, number)

    def __contains__(self, key: object) -> bool:
        return key in self.records

    def __len__(self) -> int:
        return len(self.records)

    def __iter__(self) -> Iterator[K]:
        return iter(self.records)

    def append(self, record: dict[str, Any]) -> None:
        """Add a finished trial, durably (written, flushed and fsynced) before returning.

        Raises:
            KeyError, TypeError: the record has no readable key (a bug in the caller).
        """
        key = self.key(record)
        with self.path.open("a", encoding="utf-8") as f:
            f.write(scrub_env(json.dumps(record, default=str)) + "\n")
            f.flush()
            os.fsync(f.fileno())
        self.records[key] = record


def write_json(path: Path, data: Any) -> None:
    """Write JSON atomically: a crash or Ctrl-C leaves the old file or the new one, never half of one."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(scrub_env(json.dumps(data, indent=2, default=str)) + "\n", encoding="utf-8")
    os.replace(tmp, path)
