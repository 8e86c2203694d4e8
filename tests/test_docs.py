"""The docs' commands and snippets run: no page can name a command, a flag or a function that is gone.

Every ``skillpoint ...`` line in a fenced ``bash`` block of README.md and docs/*.md is parsed by the
real command line (its subcommand, every flag and every required option must be there, values of
the right type); nothing is executed. Every fenced ``python`` block runs, in a fresh directory, with
the heavy settings a page shows (500 training steps, 96-px cameras) turned down, and with a tiny
demonstration store at ``data/pick.zarr`` when a snippet reads one.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
import typer.main

from skillpoint.cli import app

ROOT = Path(__file__).parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```(\w+)\n(.*?)^```", re.S | re.M)


def blocks(kind: str) -> list[tuple[str, str]]:
    """(page:line, text) of every fenced block of ``kind``."""
    out = []
    for page in PAGES:
        text = page.read_text()
        for m in FENCE.finditer(text):
            if m.group(1) == kind:
                line = text[: m.start()].count("\n") + 1
                out.append((f"{page.relative_to(ROOT)}:{line}", m.group(2)))
    return out


def commands() -> list[tuple[str, list[str]]]:
    """(where, argv) of every ``skillpoint`` command line (continuations joined, comments dropped)."""
    out = []
    for where, text in blocks("bash"):
        for line in text.replace("\\\n", " ").splitlines():
            line = line.split(" # ")[0].strip()
            for part in re.split(r"&&|;|\|", line):
                words = shlex.split(part.strip(), comments=True)
                while words and "=" in words[0] and not words[0].startswith("-"):
                    words = words[1:]  # VAR=value before the command
                if words[:1] == ["skillpoint"]:
                    out.append((where, [w for w in words[1:] if w != "..."]))
    return out


COMMANDS = commands()


COMMAND_LINE = re.compile(r"^\s*(?:[A-Z_]+=\S+\s+)*skillpoint\s", re.M)
"""A line that starts a ``skillpoint`` command (after any VAR=value), wherever on a page it stands."""


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_every_page_s_commands_and_snippets_are_read(page):
    """Each page on its own, counted apart from the fence parser: a page (or a block) whose fence the
    parser stops reading fails here, however many commands the other pages still give."""
    text = page.read_text()
    where = str(page.relative_to(ROOT))
    fences = re.findall(r"^```(\w*)", text, re.M)[::2]  # the opening fence of each block
    read = {kind: sum(w.startswith(f"{where}:") for w, _ in blocks(kind)) for kind in ("bash", "python")}
    assert read == {"bash": fences.count("bash"), "python": fences.count("python")}
    in_bash = "".join(code for w, code in blocks("bash") if w.startswith(f"{where}:"))
    parsed = sum(w.startswith(f"{where}:") for w, _ in COMMANDS)
    assert parsed >= len(COMMAND_LINE.findall(in_bash.replace("\\\n", " "))), where


@pytest.mark.parametrize(("where", "argv"), COMMANDS, ids=[f"{w} {' '.join(a[:2])}" for w, a in COMMANDS])
def test_every_documented_command_parses(where, argv):
    command = typer.main.get_command(app)
    ctx = command.context_class(command, info_name="skillpoint")  # typer's own click, not the package's
    args = list(argv)
    while hasattr(command, "get_command"):  # a group: walk down to the subcommand
        assert args, f"{where}: 'skillpoint {' '.join(argv)}' names no subcommand"
        name, args = args[0], args[1:]
        sub = command.get_command(ctx, name)
        assert sub is not None, (
            f"{where}: no command 'skillpoint ... {name}' (in: skillpoint {' '.join(argv)})"
        )
        command, ctx = sub, sub.context_class(sub, info_name=name, parent=ctx)
    try:
        command.make_context(command.name, args, parent=ctx.parent)
    except Exception as exc:  # a missing required option, an unknown flag, a value of the wrong type
        message = exc.format_message() if hasattr(exc, "format_message") else str(exc)
        pytest.fail(f"{where}: skillpoint {' '.join(argv)}\n  {message}")


TINY = [
    (r"TrainConfig\(steps=500\)", "TrainConfig(steps=2, batch_size=4)"),
    (r"steps=500", "steps=2"),
]


def _tiny_store(path: Path) -> None:
    import numpy as np

    from skillpoint.data.store import DemoStore

    cams = {k: {"height": 96, "width": 96} for k in ("wrist", "front", "side")}
    store = DemoStore.create(path, task="toy", skill="pick", cameras=cams, control_hz=10.0, config={})
    rng = np.random.default_rng(0)
    for _ in range(2):
        steps = 12
        store.add_episode(
            {
                **{
                    k: rng.integers(0, 255, (steps, 96, 96, 3), dtype=np.uint8)
                    for k in ("wrist", "front", "side")
                },
                "ee_pose": rng.normal(size=(steps, 4)).astype(np.float32),
                "ee_pose_rel": rng.normal(size=(steps, 4)).astype(np.float32),
                "gripper": rng.uniform(0, 0.04, (steps, 1)).astype(np.float32),
                "wrench": rng.normal(size=(steps, 6)).astype(np.float32),
                "action": rng.uniform(-1, 1, (steps, 5)).astype(np.float32),
            }
        )


SNIPPETS = [
    # a snippet that trains a policy (on the tiny store, for 2 steps) still takes ~20 s: the slow tier
    pytest.param(where, code, id=where, marks=[pytest.mark.slow] if "train_policy(" in code else [])
    for where, code in blocks("python")
]


@pytest.mark.parametrize(("where", "code"), SNIPPETS)
def test_every_documented_python_snippet_runs(where, code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for pattern, replacement in TINY:
        code = re.sub(pattern, replacement, code)
    if "data/pick.zarr" in code:
        _tiny_store(tmp_path / "data" / "pick.zarr")
    from remote.serving import free_ports

    # a page's example port (tcp://127.0.0.1:5599) may be taken here: a free one instead
    code = re.sub(r"tcp://127\.0\.0\.1:\d+", lambda _: f"tcp://127.0.0.1:{free_ports(1)[0]}", code)
    try:
        exec(compile(code, where, "exec"), {"__name__": "__doc_snippet__"})
    except Exception as exc:  # the page shows code that does not run
        pytest.fail(f"{where}: the snippet raises {type(exc).__name__}: {exc}")
