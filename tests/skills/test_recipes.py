"""Skill recipes: named, validated, and what they record and train."""

import pytest
from typer.testing import CliRunner

from skillpoint.cli import app
from skillpoint.errors import ConfigError
from skillpoint.skills.recipes import RECIPES, SkillPlan, SkillRecipe, get_recipe


def test_the_paper_recipe_is_the_papers_budget_from_the_handover():
    paper = get_recipe("paper")
    assert {s: paper.collect_config(s).episodes for s in paper.skills} == {
        "pick": 10,
        "insert": 10,
        "place": 10,
    }
    assert all(paper.train_config(s).steps == 500 for s in paper.skills)
    assert all(paper.collect_config(s).starts == ("handover",) for s in paper.skills)
    assert (
        paper.collect_config("insert").search_fraction == 0.3
        and paper.collect_config("pick").search_fraction == 0
    )
    assert paper.describe() == "paper: 10 demonstrations x 500 steps per primitive (handover starts)"


def test_the_broad_recipe_covers_the_pick_and_place_starts_and_keeps_the_papers_insert():
    broad, paper = get_recipe("broad"), get_recipe("paper")
    assert set(broad.collect_config("pick").starts) == {"handover", "seated", "tip", "beside"}
    assert set(broad.collect_config("place").starts) == {"handover", "crowded"}
    for skill in ("pick", "place"):
        policy = broad.train_config(skill).policy
        assert policy.image_keys == ("wrist",) and policy.feature_shift == 0
        assert broad.train_config(skill).steps == 2000
    # the insert is the paper's, demonstration for demonstration and step for step
    assert broad.collect_config("insert") == paper.collect_config("insert")
    assert broad.train_config("insert") == paper.train_config("insert")
    assert broad.to_json()["plans"]["pick"]["starts"].count("handover") == 2  # handover weighs double
    assert broad.describe().startswith("broad: demonstrations x steps: pick 100 x 2000 from handover, seated")


def test_a_recipe_names_a_count_for_every_primitive_it_makes_and_unknown_names_are_refused():
    with pytest.raises(ConfigError, match="insert"):
        SkillRecipe("x", "", plans={"pick": SkillPlan(10)}, skills=("pick", "insert"))
    with pytest.raises(ConfigError, match="grasp"):
        SkillRecipe("x", "", plans={"grasp": SkillPlan(1)}, skills=("grasp",))
    with pytest.raises(ConfigError, match="paper, broad"):
        get_recipe("huge")
    assert get_recipe("paper").with_skills(("place",)).skills == ("place",)


def test_the_cli_lists_the_recipes_and_refuses_an_unknown_one(tmp_path):
    runner = CliRunner()
    listed = runner.invoke(app, ["skills", "recipes"])
    assert listed.exit_code == 0
    for name in RECIPES:
        assert f"{name}: " in listed.output
    refused = runner.invoke(app, ["skills", "train", "--recipe", "huge", "--out", str(tmp_path / "s")])
    assert refused.exit_code != 0 and "unknown recipe" in refused.output
    assert not (tmp_path / "s").exists()  # nothing made
