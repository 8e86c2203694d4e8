"""`bench paper`: both experiments, their tables and plots, from one command (on dev seeds here)."""

import json

from PIL import Image
from typer.testing import CliRunner

from skillpoint.cli import app

runner = CliRunner()


def test_one_command_writes_both_experiments_tables_and_plots_and_resumes(tmp_path):
    out = tmp_path / "paper"
    args = ["bench", "paper", "--split", "dev", "--task", "gear-1", "--episodes", "1", "--packs", "2"]
    args += ["--point-noise", "perfect", "--point-noise", "8", "--scene-size", "128", "--out", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    results = json.loads((out / "results.json").read_text())
    assert results["split"] == "dev" and results["first_seed"] == 100_000
    # Experiment 1: two packs of gear-1 (its seed 100000: a pick, an insert), under both conditions
    selection = results["selection"]
    assert {r["condition"] for r in selection} == {"perfect points", "gauss 8 px"}
    assert {r["question"] for r in selection} >= {"pick", "insert"}
    assert all(r["baseline"] and r["column"] == "oracle+rule" and r["n"] >= 1 for r in selection)
    # Experiment 2: the scripted skills' rows (no --skills), one per condition, labelled as reading truth
    rows = results["execution"]
    assert [r["point_noise_label"] for r in rows] == ["perfect points", "gauss 8 px"]
    assert all(r["n"] == 1 and r["task"] == "gear-1" and r["pointer"] == "oracle" for r in rows)
    assert all("the scripted skills" in r["reads_truth"] and r["baseline"] for r in rows)
    table = (out / "table.md").read_text()
    assert "## Experiment 1" in table and "## Experiment 2" in table and "dev seeds from 100000" in table
    assert f"| gear-1 | {rows[0]['row']} | {rows[0]['k']}/1" in table
    for name in ("success_vs_pointing_error.png", "skills_and_judges.png"):
        with Image.open(out / name) as image:
            assert image.size[0] > 300 and image.size[1] > 200
    # resumable: a rerun runs nothing again (the episode logs keep their one line per row and seed)
    again = runner.invoke(app, args)
    assert again.exit_code == 0, again.output
    episodes = (out / "execute" / "gear-1-oracle" / "episodes.jsonl").read_text().splitlines()
    assert len(episodes) == 2


def test_the_test_split_is_the_default_and_a_learned_pointer_must_be_a_checkpoint(tmp_path):
    from skillpoint.bench.paper import PaperConfig
    from skillpoint.errors import ConfigError

    assert PaperConfig().split == "test" and PaperConfig().pointers == ("oracle",)
    try:
        PaperConfig(pointer="molmo")
    except ConfigError as exc:
        assert "pointer must be learned:DIR" in str(exc)
    else:
        raise AssertionError("a pointer other than learned:DIR was accepted")
