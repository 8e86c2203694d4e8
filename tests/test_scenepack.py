import json

import numpy as np
import pytest
from typer.testing import CliRunner

from mocks.chat_server import Reply, ScriptedChatServer
from skillpoint.cli import app
from skillpoint.errors import ScenePackError
from skillpoint.geometry import CameraModel
from skillpoint.perception import OraclePointer, mark
from skillpoint.scenepack import (
    ScenePackSpec,
    find_scene_packs,
    load_scene_pack,
    score_decision,
    write_scene_pack,
)
from skillpoint.types import Decision, SceneImages

OBJECTS = ["small gear", "large gear"]
LOCATIONS = ["left shaft", "right shaft"]
POINTS = {
    "object": {"small gear": (30.0, 30.0), "large gear": (90.0, 30.0)},
    "current": {
        "small gear": (40.0, 100.0),
        "large gear": (120.0, 100.0),
        "left shaft": (50.0, 40.0),
        "right shaft": (110.0, 40.0),
    },
    "goal": {
        "small gear": (50.0, 40.0),
        "large gear": (110.0, 40.0),
        "left shaft": (50.0, 40.0),
        "right shaft": (110.0, 40.0),
    },
}


def _spec(**kw):
    base = dict(
        environment="sim",
        objects=OBJECTS,
        locations=LOCATIONS,
        question="pick",
        accept={"skill": ["pick"], "object": ["small gear", "large gear"], "target": None},
        points=POINTS,
    )
    return ScenePackSpec(**(base | kw))


def _images(w=160, h=120):
    rng = np.random.default_rng(3)
    return SceneImages(
        {n: rng.integers(0, 255, (h, w, 3), dtype=np.uint8) for n in ("object", "current", "goal")}
    )


def _camera(w=160, h=120):
    return CameraModel("scene", w, h, 40.0, np.array([0.0, -0.5, 0.5]), np.eye(3))


def test_round_trip(tmp_path):
    images = _images()
    depth = np.random.default_rng(0).uniform(0.4, 0.9, (120, 160)).astype(np.float32)
    path = write_scene_pack(
        tmp_path / "s0", _spec(metadata={"seed": 3}), images, depth=depth, camera=_camera()
    )
    assert path.name == "scene.json"
    spec, loaded = load_scene_pack(tmp_path / "s0")
    for name in ("object", "current", "goal"):
        assert np.array_equal(loaded.images[name], images.images[name])
    assert np.array_equal(loaded.depth, depth)
    assert loaded.camera.width == 160 and spec.depth == "depth.npy"
    assert spec.points["current"]["large gear"] == (120.0, 100.0)
    assert spec.metadata == {"seed": 3}
    ctx = spec.context()
    assert ctx.objects == tuple(OBJECTS) and ctx.holding is None
    assert find_scene_packs(tmp_path) == [tmp_path / "s0"]


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"version": 2}, "version"),
        ({"question": "fly"}, "question"),
        ({"holding": "bolt"}, "holding"),
        ({"accept": {"skill": ["jump"]}}, "accept.skill"),
        ({"accept": {"skill": ["pick"], "object": ["bolt"]}}, "accept.object"),
        ({"locations": ["small gear"]}, "unique"),
        ({"objects": []}, "objects"),
        ({"surprise": 1}, "surprise"),
        ({"images": {"object": "../x.png", "current": "c.png", "goal": "g.png"}}, "images.object"),
        ({"camera": {"name": "x"}}, "camera"),
        ({"under": [["spacer ring", "small gear"]]}, "under"),
    ],
)
def test_invalid_fields_are_named(tmp_path, change, field):
    write_scene_pack(tmp_path, _spec(), _images())
    data = json.loads((tmp_path / "scene.json").read_text()) | change
    (tmp_path / "scene.json").write_text(json.dumps(data))
    with pytest.raises(ScenePackError, match=field):
        load_scene_pack(tmp_path)


def test_missing_files_and_size_mismatches(tmp_path):
    with pytest.raises(ScenePackError, match=r"scene\.json is missing"):
        load_scene_pack(tmp_path)
    (tmp_path / "scene.json").write_text("{not json")
    with pytest.raises(ScenePackError, match="not valid JSON"):
        load_scene_pack(tmp_path)
    write_scene_pack(tmp_path, _spec(), _images())
    (tmp_path / "goal.png").unlink()
    with pytest.raises(ScenePackError, match=r"goal\.png: image file is missing"):
        load_scene_pack(tmp_path)
    small = _images()
    small.images["goal"] = small.images["goal"][:60]
    write_scene_pack(tmp_path, _spec(), small)
    with pytest.raises(ScenePackError, match="same camera"):
        load_scene_pack(tmp_path)
    write_scene_pack(tmp_path / "d", _spec(), _images(), depth=np.zeros((5, 5)))
    with pytest.raises(ScenePackError, match="depth"):
        load_scene_pack(tmp_path / "d")


def _marked():
    images = _images()
    result = OraclePointer(POINTS).point(images, OBJECTS, LOCATIONS)
    return mark(images, result, OBJECTS, LOCATIONS)


def _id(scene, label):
    return next(m.id for m in scene.in_image("current") if m.label == label)


def test_scoring():
    sc = _marked()
    pick = _spec()
    assert score_decision(Decision("pick", _id(sc, "large gear"), None), sc, pick)
    assert not score_decision(Decision("pick", _id(sc, "left shaft"), None), sc, pick)
    assert not score_decision(Decision("done", None, None), sc, pick)
    goal_id = next(m.id for m in sc.in_image("goal") if m.label == "large gear")
    assert not score_decision(Decision("pick", goal_id, None), sc, pick)  # not a current-image marker
    insert = _spec(
        question="insert",
        holding="large gear",
        accept={"skill": ["insert"], "object": ["large gear"], "target": ["right shaft"]},
    )
    assert score_decision(Decision("insert", None, _id(sc, "right shaft")), sc, insert)  # object_id optional
    assert score_decision(Decision("insert", _id(sc, "large gear"), _id(sc, "right shaft")), sc, insert)
    assert not score_decision(Decision("insert", _id(sc, "small gear"), _id(sc, "right shaft")), sc, insert)
    assert not score_decision(Decision("insert", None, _id(sc, "left shaft")), sc, insert)
    unscored = _spec(accept={"skill": None, "object": None, "target": None})
    assert score_decision(Decision("init", None, None), sc, unscored)


def test_cli_decide_offline(tmp_path):
    write_scene_pack(tmp_path, _spec(), _images())
    result = CliRunner().invoke(app, ["decide", "--scene", str(tmp_path)])
    assert result.exit_code == 0, result.output
    out = tmp_path / "decision"
    record = json.loads((out / "decision.json").read_text())
    assert record["correct"] is True and record["decision"]["skill"] == "pick"
    assert record["decision"]["object_label"] == "small gear"
    assert record["decision"]["rationale"].startswith("[rule baseline]")
    assert {p.name for p in out.iterdir()} == {
        "decision.json",
        "markers.json",
        "prompt.txt",
        "responses.json",
        "marked_object.png",
        "marked_current.png",
        "marked_goal.png",
    }
    assert "## 3. Available primitive skills" in (out / "prompt.txt").read_text()
    assert "[rule baseline]" in result.output
    oracle = CliRunner().invoke(
        app, ["decide", "--scene", str(tmp_path), "--reasoner", "oracle", "--out", str(tmp_path / "o")]
    )
    assert oracle.exit_code == 0, oracle.output
    assert json.loads((tmp_path / "o" / "decision.json").read_text())["correct"] is True


def test_cli_decide_with_a_model_server(tmp_path, monkeypatch):
    monkeypatch.setenv("SKILLPOINT_TEST_KEY", "sk-leak-check-cli-key-0042")
    write_scene_pack(tmp_path, _spec(), _images())
    _spec_loaded, images = load_scene_pack(tmp_path)
    sc = mark(images, OraclePointer(POINTS).point(images, OBJECTS, LOCATIONS), OBJECTS, LOCATIONS)
    bad = json.dumps({"reasoning": "x", "skill": "pick", "object_id": 1, "target_id": None})  # object image
    good = json.dumps(
        {"reasoning": "large first", "skill": "pick", "object_id": _id(sc, "large gear"), "target_id": None}
    )
    with ScriptedChatServer([Reply(bad), Reply(good)]) as server:
        result = CliRunner().invoke(
            app,
            [
                "decide",
                "--scene",
                str(tmp_path),
                "--reasoner",
                "openai",
                "--model",
                "gpt-5-mini",
                "--base-url",
                server.base_url,
                "--api-key-env",
                "SKILLPOINT_TEST_KEY",
                "--cache",
                str(tmp_path / "cache"),
            ],
        )
        assert result.exit_code == 0, result.output
        assert len(server.chat_requests) == 2
    out = tmp_path / "decision"
    record = json.loads((out / "decision.json").read_text())
    assert record["correct"] is True and record["prompt_sent"] is True
    rows = json.loads((out / "responses.json").read_text())
    assert [r["response"] for r in rows] == [bad, good]
    assert "<image:current>" in (out / "prompt.txt").read_text()
    for f in [*out.iterdir(), *(tmp_path / "cache").rglob("*.json")]:
        if f.suffix in (".json", ".txt"):
            assert "sk-leak-check-cli-key-0042" not in f.read_text()


def test_a_pack_keeps_the_goal_depth_and_its_cell_file_and_a_bad_cell_file_is_named(tmp_path):
    from skillpoint.scenepack import load_pack_cell

    images = _images()
    depth = np.full((120, 160), 0.5, np.float32)
    with_goal = SceneImages(images.images, depth=depth, camera=_camera(), goal_depth=depth + 0.1)
    write_scene_pack(tmp_path / "p", _spec(), with_goal)
    spec, loaded = load_scene_pack(tmp_path / "p")
    np.testing.assert_array_equal(loaded.goal_depth, depth + 0.1)
    assert spec.cell is None and load_pack_cell(tmp_path / "p", spec) is None  # no cell: unchecked
    (tmp_path / "p" / "cell.toml").write_text("parts = [not toml")
    bad = spec.model_copy(update={"cell": "cell.toml"})
    with pytest.raises(ScenePackError, match=r"cell\.toml is not a readable TOML cell file"):
        load_pack_cell(tmp_path / "p", bad)
    with pytest.raises(ValueError, match="inside the pack"):
        _spec(cell="../elsewhere/cell.toml")
