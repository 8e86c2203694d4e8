"""The trial log both benches resume from (`skillpoint.bench.trials`): its promises, one by one."""

import json
import logging
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from skillpoint.bench.execute import ExecuteConfig, run_execute
from skillpoint.bench.trials import TrialLog, output_lock, write_json
from skillpoint.errors import ConfigError


def _key(record):
    return (str(record["row"]), int(record["seed"]))


def _lines(path):
    return path.read_text().splitlines()


# --- resume ---------------------------------------------------------------------------------------


def test_a_corrupt_middle_line_is_skipped_with_a_warning_and_the_lines_around_it_are_kept(tmp_path, caplog):
    path = tmp_path / "episodes.jsonl"
    rows = [{"row": "a", "seed": s, "success": True} for s in range(3)]
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    lines = _lines(path)
    lines[1] = lines[1][:9] + "\x00garbage" + lines[1][9:]  # a bad sector, an editor's accident
    path.write_text("\n".join(lines) + "\n")
    with caplog.at_level(logging.WARNING, logger="skillpoint.bench.trials"):
        log = TrialLog(path, _key)
    assert list(log) == [("a", 0), ("a", 2)]  # seed 1 runs again
    assert f"{path}:2: unreadable record skipped" in caplog.text
    assert _lines(path) == lines  # a middle line is not trimmed: only a torn last one is
    log.append({"row": "a", "seed": 1, "success": False})
    assert list(TrialLog(path, _key)) == [("a", 0), ("a", 2), ("a", 1)]


def test_a_key_logged_twice_with_different_records_counts_once_and_the_later_record_wins(tmp_path):
    path = tmp_path / "episodes.jsonl"
    first = {"row": "a", "seed": 0, "success": False, "note": "first"}
    later = {"row": "a", "seed": 0, "success": True, "note": "later"}
    other = {"row": "a", "seed": 1, "success": False}
    path.write_text("".join(json.dumps(r) + "\n" for r in (first, other, later)))
    log = TrialLog(path, _key)
    assert len(log) == 2 and log.records[("a", 0)] == later
    assert list(log) == [("a", 0), ("a", 1)]  # in the order the keys were first logged


def test_a_record_holding_a_key_is_scrubbed_on_its_way_to_the_file(tmp_path, monkeypatch):
    """A model server's error can quote the request back; the log must not keep the credential."""
    secret = "sk-test-0123456789abcdefXYZ"
    monkeypatch.setenv("MY_SERVER_API_KEY", "my-own-secret-value")
    path = tmp_path / "trials.jsonl"
    log = TrialLog(path, _key)
    error = f"401 from the server: Authorization: Bearer {secret}; key my-own-secret-value rejected"
    log.append({"row": "a", "seed": 0, "error": error})
    text = path.read_text()
    assert secret not in text and "my-own-secret-value" not in text
    assert "[redacted]" in text
    assert json.loads(text)["error"].startswith("401 from the server: Authorization: Bearer [redacted]")


# --- write_json ----------------------------------------------------------------------------------


def test_write_json_interrupted_before_the_rename_leaves_the_old_file_whole_and_no_temporary(
    tmp_path, monkeypatch
):
    from skillpoint.bench import trials

    path = tmp_path / "results.json"
    write_json(path, {"rows": [1, 2, 3]})
    old = path.read_bytes()

    def interrupted(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(trials.os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_json(path, {"rows": list(range(10_000))})
    assert path.read_bytes() == old and json.loads(old) == {"rows": [1, 2, 3]}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.json"]


def test_write_json_replaces_the_file_in_one_rename_with_its_bytes_synced(tmp_path, monkeypatch):
    from skillpoint.bench import trials

    path = tmp_path / "results.json"
    write_json(path, {"a": 1})
    events = []
    real_fsync, real_replace = trials.os.fsync, trials.os.replace
    monkeypatch.setattr(trials.os, "fsync", lambda fd: (events.append("fsync"), real_fsync(fd))[1])

    def replace(src, dst):
        events.append("replace")
        assert json.loads(Path(src).read_text()) == {"a": 2}  # the new file is whole before the rename
        assert json.loads(path.read_text()) == {"a": 1}  # and the old one untouched until it
        real_replace(src, dst)

    monkeypatch.setattr(trials.os, "replace", replace)
    write_json(path, {"a": 2})
    assert events == ["fsync", "replace"] and json.loads(path.read_text()) == {"a": 2}


# --- one bench per output directory --------------------------------------------------------------

HOLDER = textwrap.dedent(
    """
    import sys
    from pathlib import Path
    from skillpoint.bench.trials import output_lock
    with output_lock(Path(sys.argv[1]), "bench execute"):
        print("locked", flush=True)
        sys.stdin.read()  # until the test closes it
    """
)


@pytest.fixture
def other_bench(tmp_path):
    """Another process holding ``tmp_path / "out"`` as a running bench would; yields it."""
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(out)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout.readline().strip() == "locked"
    yield out, proc
    proc.stdin.close()
    proc.wait(timeout=30)


def test_a_second_bench_into_a_directory_in_use_refuses_naming_it_and_the_other_process(other_bench):
    out, proc = other_bench
    log = out / "episodes.jsonl"
    log.write_text('{"row": "a", "seed": 100000, "succ')  # the other run's line, half written
    with pytest.raises(ConfigError) as refused:
        run_execute(ExecuteConfig(task="gear-1", episodes=1), out)
    message = str(refused.value)
    assert message.startswith(f"{out} is in use by another bench (pid {proc.pid}, bench execute, since ")
    assert "wait for it to finish, or use another --out" in message
    assert log.read_text() == '{"row": "a", "seed": 100000, "succ'  # its torn line is not trimmed
    assert not (out / "results.json").exists() and not (out / "config.json").exists()


def test_the_lock_is_released_when_the_bench_ends(tmp_path):
    out = tmp_path / "out"
    with (
        output_lock(out, "bench select"),
        pytest.raises(ConfigError, match=rf"pid {os.getpid()}, bench select"),
        output_lock(out, "bench select"),
    ):
        pass
    with output_lock(out, "bench select"):  # free again
        pass


def test_the_cli_refuses_in_one_line_with_exit_2(other_bench, capsys):
    from skillpoint.cli import main

    out, proc = other_bench
    with pytest.raises(SystemExit) as stop:
        main(["bench", "execute", "--task", "gear-1", "--episodes", "1", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert stop.value.code == 2 and len(err) == 1
    assert err[0].startswith(f"error: {out} is in use by another bench (pid {proc.pid}")
