"""``skillpoint pointer train`` / ``pointer eval`` on tiny settings, and ``learned:DIR`` in the benches."""

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from skillpoint.cli import app, main
from skillpoint.perception.learned_pointer import LABEL, NOT_TRAINED
from skillpoint.scenepack import ScenePackSpec, write_scene_pack
from skillpoint.types import IMAGE_NAMES, SceneImages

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


def _summary_line(kind, s):
    """A row's line for one image kind, as `skillpoint.pointer.evaluate.format_rows` prints it."""

    def pct(x):
        return "  n/a " if x is None else f"{100 * x:5.1f} %"

    def px(x):
        return " n/a" if x is None else f"{x:4.1f}"

    return (
        f"  {kind}: inside mask {pct(s['inside_mask'])} (of {s['visible']}), median {px(s['median_px'])} px, "
        f"p90 {px(s['p90_px'])} px, wrong part {pct(s['wrong_part'])}, missing {pct(s['missing'])}, "
        f"spurious {pct(s['spurious'])}"
    )


def test_pointer_eval_prints_a_line_per_image_kind_beside_the_oracle_rows(trained, tmp_path):
    out, _ = trained
    report = tmp_path / "eval.json"
    args = ["pointer", "eval", "--pointer", f"learned:{out}", *TINY, "--no-variants", "--out", str(report)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    data = json.loads(report.read_text())
    rows = data["rows"]
    assert [r["label"] for r in rows] == [f"{LABEL} {out}", "oracle + gauss 8 px", "oracle + mask + miss 10%"]
    assert rows[1]["images"]["object"]["names"] == 2  # two scenes of one gear: each object image once
    # gear-1 has 1 gear and 3 shafts: the current images of 2 scenes hold 2 x 4 names, all visible
    current = [r["images"]["current"] for r in rows]
    assert [(c["names"], c["visible"]) for c in current] == [(8, 8), (8, 8), (8, 8)]
    expected = ["scene 1: gear-1 seed 100000", "scene 2: gear-1 seed 100001"]  # the held-out seeds
    for row in rows:  # each row: its label, then object, current and goal lines of its JSON numbers
        expected += [
            f"{row['label']}:",
            *(_summary_line(k, row["images"][k]) for k in ("object", "current", "goal")),
        ]
    for row in rows:  # 2 scenes of 1 current image: 2 image sets, each a scene's first
        ms = row["latency_ms"]
        p50, p90 = f"{ms['median']:.0f}", f"{ms['p90']:.0f}"
        expected.append(f"{row['label']}: {p50} ms per image set (median; p90 {p90} ms) over 2 sets")
    lines = result.output.splitlines()
    assert lines[: len(expected)] == expected
    before, after = data["load_average"]
    wall = data["wall_s"]  # rounded to 0.1 s: the line's whole seconds are its floor or its ceiling
    assert lines[len(expected)] in {
        f"load average {before:.2f} before, {after:.2f} after; {s} s in all"
        for s in (math.floor(wall), math.ceil(wall))
    }
    assert lines[len(expected) + 1 :] == [f"written: {report}"]


def test_pointer_eval_refuses_a_pointer_that_is_not_learned(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["pointer", "eval", "--pointer", "oracle", *TINY])
    err = capsys.readouterr().err.strip().splitlines()
    assert stop.value.code == 2
    assert err == ["error: pointer eval scores learned pointers (learned:DIR), got 'oracle'"]


def test_bench_select_takes_learned_dir_as_a_column_named_closed_vocabulary(trained, tmp_path):
    out, _ = trained
    shafts = {"left shaft": (16.0, 20.0), "middle shaft": (32.0, 20.0), "right shaft": (48.0, 20.0)}
    spec = ScenePackSpec(  # one pick pack: the trained medium gear, and a spacer ring it never saw
        environment="sim",
        objects=["medium gear", "spacer ring"],
        locations=list(shafts),
        question="pick",
        accept={"skill": ["pick"], "object": ["medium gear"], "target": None},
        points={
            "object": {"medium gear": (30.0, 40.0), "spacer ring": (40.0, 40.0)},
            "current": {"medium gear": (20.0, 48.0), "spacer ring": (44.0, 48.0), **shafts},
            "goal": {"medium gear": (32.0, 20.0), "spacer ring": (48.0, 20.0), **shafts},
        },
    )
    image = np.zeros((64, 64, 3), np.uint8)
    write_scene_pack(tmp_path / "packs" / "p-pick", spec, SceneImages(dict.fromkeys(IMAGE_NAMES, image)))
    bench = tmp_path / "bench"
    args = ["bench", "select", "--packs", str(tmp_path / "packs"), "--pointer", f"learned:{out}"]
    result = runner.invoke(app, [*args, "--pointer", "oracle", "--trials", "1", "--out", str(bench)])
    assert result.exit_code == 0, result.output
    data = json.loads((bench / "results.json").read_text())
    learned, oracle = data["columns"]
    assert (learned["id"], oracle["id"]) == (f"learned:{out}+rule", "oracle+rule")
    assert (
        learned["description"]
        == f"{LABEL} ({out}); rule baseline: geometric rule on the marker table, no model"
    )
    assert learned["settings"]["pointer"] == "learned" and learned["settings"]["pointer_model"] == str(out)
    mine, theirs = data["trials"]
    assert (mine["column"], theirs["column"]) == (learned["id"], oracle["id"])
    # the learned column pointed with the checkpoint: one call per image, the unseen name missing in each
    assert mine["calls"] == 3
    assert {("object", "spacer ring"), ("current", "spacer ring"), ("goal", "spacer ring")} <= {
        tuple(m) for m in mine["missing"]
    }
    calls = json.loads((bench / mine["trace"] / "responses.json").read_text())
    assert [(c["stage"], c["backend"], c["model"], c["prompt"]) for c in calls] == [
        ("pointing", "learned", str(out), "object: medium gear, spacer ring"),
        (
            "pointing",
            "learned",
            str(out),
            "current: medium gear, spacer ring, left shaft, middle shaft, right shaft",
        ),
        (
            "pointing",
            "learned",
            str(out),
            "goal: medium gear, spacer ring, left shaft, middle shaft, right shaft",
        ),
    ]
    assert all(json.loads(c["response"])["spacer ring"] == {"missing": NOT_TRAINED} for c in calls)
    # the oracle column beside it: the pack's true points, and the rule picks the medium gear
    assert theirs["calls"] == 0 and theirs["missing"] == [] and theirs["correct"] is True
    assert (theirs["decision"]["skill"], theirs["decision"]["object_label"]) == ("pick", "medium gear")
