"""``skillpoint pointer train`` / ``pointer eval`` on tiny settings, and ``learned:DIR`` in the benches."""

import json

import pytest
from typer.testing import CliRunner

from skillpoint.bench.select import SelectConfig
from skillpoint.cli import app, main
from skillpoint.perception.learned_pointer import LABEL

runner = CliRunner()
TINY = ["--tasks", "gear-1", "--scenes", "2", "--currents", "1", "--image-size", "64", "--threads", "1"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "pointer"
    args = ["pointer", "train", *TINY, "--input-size", "64", "--hidden", "8", "--steps", "3"]
    result = runner.invoke(app, [*args, "--log-every", "1", "--val-fraction", "0", "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out, result.output


def test_pointer_train_writes_a_checkpoint_and_says_how_to_use_it(trained):
    out, output = trained
    assert f"use it with --pointer learned:{out}" in output
    assert {p.name for p in out.iterdir()} >= {"config.json", "model.safetensors", "metrics.jsonl"}
    names = json.loads((out / "config.json").read_text())["pointer"]["names"]
    assert names == ["medium gear", "left shaft", "middle shaft", "right shaft"]
    assert len((out / "metrics.jsonl").read_text().splitlines()) == 3


def test_pointer_eval_prints_a_line_per_image_kind_beside_the_oracle_rows(trained, tmp_path):
    out, _ = trained
    report = tmp_path / "eval.json"
    args = ["pointer", "eval", "--pointer", f"learned:{out}", *TINY, "--no-variants", "--out", str(report)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert f"{LABEL} {out}:" in lines
    assert "oracle + gauss 8 px:" in lines and "oracle + mask + miss 10%:" in lines
    assert sum(line.strip().startswith("current: inside mask") for line in lines) == 3
    assert any("ms per image set" in line for line in lines) and any("load average" in line for line in lines)
    rows = json.loads(report.read_text())["rows"]
    assert [r["label"] for r in rows][1:] == ["oracle + gauss 8 px", "oracle + mask + miss 10%"]
    assert rows[1]["images"]["object"]["names"] == 2  # two scenes of one gear: each object image once


def test_pointer_eval_refuses_a_pointer_that_is_not_learned(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["pointer", "eval", "--pointer", "oracle", *TINY])
    err = capsys.readouterr().err.strip().splitlines()
    assert stop.value.code == 2
    assert err == ["error: pointer eval scores learned pointers (learned:DIR), got 'oracle'"]


def test_bench_select_takes_learned_dir_as_a_column_named_closed_vocabulary(trained):
    out, _ = trained
    config = SelectConfig(packs=(out,), pointers=(f"learned:{out}", "oracle"), trials=1)
    learned, oracle = config.columns()
    assert learned.id == f"learned:{out}+rule" and oracle.id == "oracle+rule"
    assert learned.description.startswith(f"{LABEL} ({out})")
    assert learned.options.pointer == "learned" and learned.options.settings()["pointer_model"] == str(out)
