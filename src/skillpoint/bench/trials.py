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
- a key logged twice counts once (the later record wins);
- a record is scrubbed of credentials (`skillpoint.vlm.secrets.scrub_env`) on its way to the file.

One bench per output directory: a bench holds `output_lock` (an ``fcntl.flock`` on ``.bench.lock``
in it) for its whole life, from before it opens the log to after it writes its results, and a
second bench into the same directory is refused, naming the process that holds it. So the log is
never written by two runs at once, and the trim of a torn last line never cuts a line that another
run is still writing. `write_json` writes a whole file or nothing.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Generic, TypeVar

from skillpoint.errors import ConfigError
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
    """Write JSON atomically: a crash or Ctrl-C leaves the old file or the new one, never half of one.

    The new text goes to a temporary file beside ``path``, flushed and fsynced, which then replaces
    ``path`` in one rename; an interrupted write removes its temporary file. Credentials are scrubbed.
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with tmp.open("w", encoding="utf-8") as f:
            f.write(scrub_env(json.dumps(data, indent=2, default=str)) + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


LOCK_FILE = ".bench.lock"
"""The lock file a running bench holds in its output directory (`output_lock`)."""


@contextmanager
def output_lock(out: Path, what: str) -> Iterator[None]:
    """Hold ``out`` for one bench: an exclusive ``fcntl.flock`` on ``out/.bench.lock`` while inside.

    The lock file says who holds it (pid, ``what``, since when); the lock goes with the process, so a
    bench that was killed leaves nothing that blocks the next one.

    Args:
        out: the output directory (created).
        what: the bench, in words (``"bench execute"``), for the message another bench gets.

    Raises:
        ConfigError: another process holds ``out``; the message names it.
    """
    out.mkdir(parents=True, exist_ok=True)
    fd = os.open(out / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 1000, 0).decode("utf-8", errors="replace").strip() or "pid unknown"
            raise ConfigError(
                f"{out} is in use by another bench ({holder}); wait for it to finish, or use another --out"
            ) from None
        os.ftruncate(fd, 0)
        since = time.strftime("%Y-%m-%d %H:%M:%S")
        os.pwrite(fd, f"pid {os.getpid()}, {what}, since {since}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock


def stored_settings(out: Path, settings_file: str, log_file: str) -> Any | None:
    """The settings a bench in ``out`` stored in ``settings_file`` (None: a new bench); ``out`` is made.

    Raises:
        ConfigError: the settings file is not valid JSON, or the trial log ``log_file`` is there
            without it (a bench whose settings are lost cannot be continued).
    """
    out.mkdir(parents=True, exist_ok=True)
    path = out / settings_file
    if path.is_file():
        try:
            return json.loads(path.read_text(encoding="utf-8"))
        except ValueError as exc:
            raise ConfigError(f"{path} is not valid JSON ({exc}); use another --out") from None
    if (out / log_file).exists():
        raise ConfigError(f"{out} has {log_file} but no {settings_file}; use another --out")
    return None


def settings_diff(stored: Mapping[str, Any], now: Mapping[str, Any]) -> str:
    """``"key: <stored> there, <now> now"`` for each setting that differs, comma-separated."""
    return ", ".join(
        f"{k}: {stored.get(k)!r} there, {now.get(k)!r} now"
        for k in sorted(set(stored) | set(now))
        if stored.get(k) != now.get(k)
    )
