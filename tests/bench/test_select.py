import json
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mocks.chat_server import Reply, ScriptedChatServer
from skillpoint.bench.select import (
    RESULTS_FILE,
    TRIALS_FILE,
    Column,
    ReasonerSpec,
    SelectConfig,
    TrialLog,
    markdown_table,
    render_table,
    run_select,
)
from skillpoint.cli import app, main
from skillpoint.errors import ConfigError
from skillpoint.perception import OraclePointer, mark
from skillpoint.reasoning import RuleReasoner
from skillpoint.scenepack import ScenePackSpec, load_scene_pack, write_scene_pack
from skillpoint.stages import REASONERS, StageOptions
from skillpoint.types import Decision, SceneImages

OBJECTS = ["small gear", "large gear"]
LOCATIONS = ["left shaft", "right shaft"]
# The small gear is already on its goal (the left shaft); the large gear goes onto the right shaft.
GOAL = {
    "small gear": (20.0, 20.0),
    "large gear": (70.0, 20.0),
    "left shaft": (20.0, 20.0),
    "right shaft": (70.0, 20.0),
}
OBJECT_IMAGE = {"small gear": (24.0, 36.0), "large gear": (66.0, 36.0)}


def write_pack(directory: Path, question: str, environment: str = "sim") -> Path:
    """A hand-made pack: three small images and scene.json with ground-truth points."""
    if question == "pick":
        current = {**GOAL, "large gear": (70.0, 58.0)}
        extra = {"accept": {"skill": ["pick"], "object": ["large gear"], "target": None}}
    else:
        current = {**GOAL, "large gear": (48.0, 50.0)}  # in the gripper
        extra = {
            "holding": "large gear",
            "accept": {"skill": ["insert"], "object": None, "target": ["right shaft"]},
        }
    spec = ScenePackSpec(
        environment=environment,
        objects=OBJECTS,
        locations=LOCATIONS,
        question=question,
        points={"object": OBJECT_IMAGE, "current": current, "goal": GOAL},
        **extra,
    )
    rng = np.random.default_rng(len(str(directory)))
    images = SceneImages(
        {n: rng.integers(0, 255, (72, 96, 3), dtype=np.uint8) for n in ("object", "current", "goal")}
    )
    write_scene_pack(directory, spec, images)
    return directory


@pytest.fixture
def packs(tmp_path):
    root = tmp_path / "hand"
    write_pack(root / "p-pick", "pick")
    write_pack(root / "p-insert", "insert")
    return root


def _marker(scene, label, image="current"):
    return next(m.id for m in scene.in_image(image) if m.label == label)


class WrongReasoner:
    """The right skill on the wrong marker: picks the finished small gear, inserts on the left shaft."""

    def decide(self, scene, context):
        if context.holding:
            return Decision("insert", None, _marker(scene, "left shaft"), rationale="wrong on purpose")
        return Decision("pick", _marker(scene, "small gear"), None, rationale="wrong on purpose")


class CountingReasoner:
    """The rule baseline, counting calls; raises KeyboardInterrupt on call number `interrupt_at`."""

    calls = 0
    interrupt_at = None
    lock = threading.Lock()  # the workers test calls it from several threads

    def decide(self, scene, context):
        with CountingReasoner.lock:
            CountingReasoner.calls += 1
            interrupt = CountingReasoner.calls == CountingReasoner.interrupt_at
        if interrupt:
            raise KeyboardInterrupt
        return RuleReasoner().decide(scene, context)


@pytest.fixture
def counting(monkeypatch):
    monkeypatch.setitem(REASONERS, "counting", lambda *_: CountingReasoner())
    monkeypatch.setattr(CountingReasoner, "calls", 0)
    monkeypatch.setattr(CountingReasoner, "interrupt_at", None)
    return CountingReasoner


def _text(result):
    """The CLI's output with rich's line wrapping undone."""
    return " ".join(result.output.split())


def _cell(results_json, column, question, env="sim"):
    return results_json["table"][env][column][question]


def test_wrong_reasoner_scores_zero_and_oracle_scores_all(packs, tmp_path, monkeypatch):
    monkeypatch.setitem(REASONERS, "wrong", lambda *_: WrongReasoner())
    config = SelectConfig(packs=(packs,), reasoners=("wrong", "oracle", "rule"), trials=3)
    results = run_select(config, tmp_path / "out")
    data = json.loads((tmp_path / "out" / RESULTS_FILE).read_text())
    for q in ("pick", "insert"):
        assert _cell(data, "oracle+wrong", q)["k"] == 0
        assert _cell(data, "oracle+wrong", q)["n"] == 3
        assert _cell(data, "oracle+oracle", q)["k"] == 3
        assert _cell(data, "oracle+rule", q)["k"] == 3
        assert _cell(data, "oracle+oracle", q)["wilson95"][1] == 1.0
    assert results.complete and len(results.records) == 3 * 2 * 3
    wrong = [t for t in data["trials"] if t["column"] == "oracle+wrong"]
    assert {t["decision"]["object_label"] or t["decision"]["target_label"] for t in wrong} == {
        "small gear",
        "left shaft",
    }
    columns = {c["id"]: c for c in data["columns"]}
    assert columns["oracle+oracle"]["baseline"] and columns["oracle+rule"]["baseline"]
    assert "baseline" in columns["oracle+rule"]["description"]
    assert not columns["oracle+wrong"]["baseline"]  # a registered reasoner is not passed off as a baseline


def test_rule_with_oracle_pointer_is_perfect_on_sim_packs(tmp_path):
    from skillpoint.bench.packs import export_scene_packs

    export_scene_packs("gear-3-shuffled", 4, tmp_path / "sim", image_size=160)
    out = tmp_path / "runs"
    args = ["bench", "select", "--packs", str(tmp_path / "sim"), "--pointer", "oracle"]
    result = CliRunner().invoke(
        app, [*args, "--reasoner", "rule", "--reasoner", "oracle", "--trials", "2", "--out", str(out)]
    )
    assert result.exit_code == 0, _text(result)
    data = json.loads((out / RESULTS_FILE).read_text())
    assert data["environments"] == ["sim"] and data["questions"] == ["pick", "insert"]
    for column in ("oracle+rule", "oracle+oracle"):
        for q in ("pick", "insert"):
            cell = _cell(data, column, q)
            assert (cell["k"], cell["n"]) == (4, 4), (column, q, cell)
    assert "4/4 (100%)" in _text(result) and "[baseline]" in _text(result)
    trial = data["trials"][0]
    trace = out / trial["trace"]
    assert {p.name for p in trace.iterdir()} >= {
        "decision.json",
        "prompt.txt",
        "marked_current.png",
        "responses.json",
    }
    record = json.loads((trace / "decision.json").read_text())
    assert (
        record["correct"] is True
        and record["column"] == trial["column"]
        and record["trial"] == trial["trial"]
    )


def test_interrupted_bench_resumes_without_repeating_a_trial(packs, tmp_path, counting):
    out = tmp_path / "out"
    write_pack(packs / "p-pick-2", "pick")
    args = ["bench", "select", "--packs", str(packs), "--reasoner", "counting", "--out", str(out)]
    counting.interrupt_at = 4  # 3 packs x 2 trials: three finish, the fourth is cut off
    result = CliRunner().invoke(app, [*args, "--trials", "2"])
    assert result.exit_code == 130, _text(result)
    assert "rerun the same command" in _text(result)
    assert len((out / TRIALS_FILE).read_text().splitlines()) == 3
    partial = json.loads((out / RESULTS_FILE).read_text())
    assert partial["complete"] is False and partial["trials_finished"] == 3

    counting.interrupt_at = None
    result = CliRunner().invoke(app, [*args, "--trials", "2"])
    assert result.exit_code == 0, _text(result)
    assert counting.calls == 4 + 3  # the cut-off trial runs again, the finished ones do not
    lines = [json.loads(line) for line in (out / TRIALS_FILE).read_text().splitlines()]
    keys = [(r["column"], r["pack"], r["trial"]) for r in lines]
    assert len(keys) == len(set(keys)) == 6
    data = json.loads((out / RESULTS_FILE).read_text())
    assert data["complete"] is True
    assert (
        _cell(data, "oracle+counting", "pick")["n"] == 4
        and _cell(data, "oracle+counting", "insert")["n"] == 2
    )

    # More trials later: only the new ones run.
    result = CliRunner().invoke(app, [*args, "--trials", "3"])
    assert result.exit_code == 0, _text(result)
    assert counting.calls == 7 + 3
    data = json.loads((out / RESULTS_FILE).read_text())
    assert (_cell(data, "oracle+counting", "pick")["k"], _cell(data, "oracle+counting", "pick")["n"]) == (
        6,
        6,
    )

    # Fewer trials: nothing runs; the table shows the trials asked for.
    results = run_select(SelectConfig(packs=(packs,), reasoners=("counting",), trials=1), out)
    assert counting.calls == 10 and len(results.records) == 3


def test_a_torn_log_line_is_dropped_and_rerun(packs, tmp_path, counting):
    out = tmp_path / "out"
    config = SelectConfig(packs=(packs,), reasoners=("counting",), trials=1)
    run_select(config, out)
    log = out / TRIALS_FILE
    lines = log.read_text().splitlines(keepends=True)
    log.write_text(lines[0] + lines[1][: len(lines[1]) // 2])  # a crash mid-write
    assert len(TrialLog(log, lambda r: (r["column"], r["pack"], r["trial"])).records) == 1
    assert log.read_text() == lines[0]
    results = run_select(config, out)
    assert counting.calls == 3 and results.complete


def test_changed_pack_is_refused(packs, tmp_path):
    out = tmp_path / "out"
    config = SelectConfig(packs=(packs,), reasoners=("rule",), trials=1)
    run_select(config, out)
    scene = packs / "p-pick" / "scene.json"
    data = json.loads(scene.read_text())
    data["accept"]["object"] = ["small gear"]
    scene.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match=r"p-pick .* changed"):
        run_select(config, out)
    # A new output directory is fine.
    assert run_select(config, tmp_path / "out2").complete


def test_openai_reasoner_against_a_scripted_server(packs, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("SKILLPOINT_TEST_KEY", "sk-leak-check-bench-0099")
    spec, images = load_scene_pack(packs / "p-pick")
    scene = mark(images, OraclePointer(spec.points).point(images, OBJECTS, LOCATIONS), OBJECTS, LOCATIONS)

    def answer(skill, obj=None, target=None):
        return Reply(json.dumps({"reasoning": "r", "skill": skill, "object_id": obj, "target_id": target}))

    large, small, right = (
        _marker(scene, "large gear"),
        _marker(scene, "small gear"),
        _marker(scene, "right shaft"),
    )
    script = [
        answer("insert", None, right),  # trial 0, p-insert (packs run in path order): right
        answer("pick", large),  # trial 0, p-pick: right
        answer("insert", None, right),  # trial 1, p-insert: right
        answer("pick", small),  # trial 1, p-pick: a wrong marker
    ] + [Reply("not json")] * 3  # trial 2, p-insert: invalid three times (max_reasks 2)
    script += [answer("pick", large)]  # trial 2, p-pick: right
    out, cache = tmp_path / "out", tmp_path / "cache"
    base = ["bench", "select", "--packs", str(packs), "--reasoner", "openai:gpt-4.1", "--trials", "3"]
    opts = ["--api-key-env", "SKILLPOINT_TEST_KEY", "--cache", str(cache), "--max-reasks", "2"]
    with ScriptedChatServer(script) as server:
        result = CliRunner().invoke(app, [*base, *opts, "--base-url", server.base_url, "--out", str(out)])
        assert result.exit_code == 0, _text(result)
        assert len(server.chat_requests) == 8
        assert all(r.body["model"] == "gpt-4.1" for r in server.chat_requests)
    data = json.loads((out / RESULTS_FILE).read_text())
    column = "oracle+openai:gpt-4.1"
    pick, insert = _cell(data, column, "pick"), _cell(data, column, "insert")
    assert (pick["k"], pick["n"]) == (2, 3)
    assert (insert["k"], insert["n"], insert["errors"]) == (2, 3, 1)
    assert pick["text"].startswith("2/3 (67%) [")
    failed = next(t for t in data["trials"] if t["decision"] is None)
    assert failed["correct"] is False and "no valid decision" in failed["error"]
    assert failed["question"] == "insert" and failed["trial"] == 2
    record = json.loads((out / failed["trace"] / "decision.json").read_text())
    assert record["attempts"] == ["not json"] * 3
    # every call counts, a failed decision's three included
    assert all(t["tokens"]["prompt_tokens"] >= 100 for t in data["trials"])
    assert failed["calls"] == 3 and failed["latency_s"] > 0
    assert not next(c for c in data["columns"] if c["id"] == column)["baseline"]

    # Each trial is its own cache entry: a fresh bench replays the answered ones with no request; the
    # replies rejected as invalid were never served from the cache, so that trial asks again.
    with ScriptedChatServer([Reply("not json")] * 3) as server:
        again = CliRunner().invoke(
            app, [*base, *opts, "--base-url", server.base_url, "--out", str(tmp_path / "o2")]
        )
        assert again.exit_code == 0, _text(again)
        assert len(server.chat_requests) == 3
    replay = json.loads((tmp_path / "o2" / RESULTS_FILE).read_text())
    assert replay["table"] == data["table"]

    # Other settings under the same column name are refused.
    with pytest.raises(SystemExit) as refused:
        main([*base, *opts, "--base-url", "http://x/v1", "--out", str(out), "--votes", "2"])
    assert refused.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "votes: 1 there, 2 now" in err[0]

    for f in [*out.rglob("*.json"), *out.rglob("*.jsonl"), *out.rglob("*.txt"), *cache.rglob("*.json")]:
        assert "sk-leak-check-bench-0099" not in f.read_text()


def test_an_unavailable_server_skips_its_column_and_keeps_the_rest(packs, tmp_path, monkeypatch):
    monkeypatch.setenv("SKILLPOINT_TEST_KEY", "k")
    out = tmp_path / "out"
    args = ["bench", "select", "--packs", str(packs), "--reasoner", "rule", "--reasoner", "openai:gpt-4.1"]
    with ScriptedChatServer([], default=Reply(status=401, error="bad key")) as server:
        opts = ["--base-url", server.base_url, "--api-key-env", "SKILLPOINT_TEST_KEY", "--trials", "2"]
        result = CliRunner().invoke(app, [*args, *opts, "--out", str(out)])
        assert len(server.chat_requests) == 1  # the column stops at its first refusal
    assert result.exit_code == 1, _text(result)
    assert "oracle+openai:gpt-4.1 unavailable" in _text(result) and "refused the credentials" in _text(result)
    data = json.loads((out / RESULTS_FILE).read_text())
    assert data["complete"] is False and data["trials_finished"] == 4
    assert (
        _cell(data, "oracle+rule", "pick")["n"] == 2
        and _cell(data, "oracle+openai:gpt-4.1", "pick")["n"] == 0
    )
    openai_column = next(c for c in data["columns"] if c["id"] == "oracle+openai:gpt-4.1")
    assert "refused the credentials" in openai_column["unavailable"]
    # With the server back, the rerun runs only the skipped column.
    with ScriptedChatServer([], default=Reply(json.dumps({"reasoning": "", "skill": "done"}))) as server:
        opts = ["--base-url", server.base_url, "--api-key-env", "SKILLPOINT_TEST_KEY", "--trials", "2"]
        result = CliRunner().invoke(app, [*args, *opts, "--out", str(out)])
        assert result.exit_code == 0, _text(result)
        assert len(server.chat_requests) >= 4  # (done while holding is re-asked)
    data = json.loads((out / RESULTS_FILE).read_text())
    assert data["complete"] is True
    for q in ("pick", "insert"):
        cell = _cell(data, "oracle+openai:gpt-4.1", q)
        assert (cell["k"], cell["n"]) == (0, 2)  # done is never the accepted answer here
        assert _cell(data, "oracle+rule", q)["n"] == 2


def test_table_layout_rows_are_environments(tmp_path):
    from rich.console import Console

    root = tmp_path / "packs"
    for env in ("real-1", "sim"):
        write_pack(root / env / "a", "pick", environment=env)
        write_pack(root / env / "b", "insert", environment=env)
    extra = tmp_path / "real2"
    write_pack(extra / "c", "pick", environment="real-2")  # a second root; no insert pack here
    config = SelectConfig(packs=(root, extra), reasoners=("rule", "oracle"), trials=1)
    results = run_select(config, tmp_path / "out")
    data = results.to_json()
    assert data["environments"] == ["sim", "real-1", "real-2"]
    assert data["questions"] == ["pick", "insert"]
    assert list(data["table"]["sim"]) == ["oracle+rule", "oracle+oracle"]
    assert data["table"]["real-2"]["oracle+rule"]["insert"] is None
    assert data["table"]["real-1"]["oracle+rule"]["pick"]["text"] == "1/1 (100%) [21-100]"
    assert data["packs"] == {
        "sim": {"pick": 1, "insert": 1},
        "real-1": {"pick": 1, "insert": 1},
        "real-2": {"pick": 1},
    }
    assert {t["pack"] for t in data["trials"]} == {
        "packs/real-1/a",
        "packs/real-1/b",
        "packs/sim/a",
        "packs/sim/b",
        "real2/c",
    }

    table = render_table(results)
    assert len(table.columns) == 1 + 2 * 2 and table.row_count == 3
    console = Console(width=200, record=True)
    console.print(table)
    text = console.export_text()
    head = "oracle+rule (perfect points) [baseline]"
    assert head in text and "Insert" in text
    md = markdown_table(results).splitlines()
    assert md[0].startswith(f"| Env. | {head} Pick | {head} Insert |")
    assert [line.split("|")[1].strip() for line in md[2:]] == ["sim", "real-1", "real-2"]
    assert (tmp_path / "out" / "table.md").read_text().splitlines() == md


def test_config_errors_are_clear(packs, tmp_path):
    assert ReasonerSpec.parse("openai:qwen2.5vl:7b") == ReasonerSpec("openai", "qwen2.5vl:7b")
    assert str(ReasonerSpec.parse("rule")) == "rule"
    with pytest.raises(ConfigError, match="takes no model"):
        ReasonerSpec.parse("rule:gpt-4.1")
    with pytest.raises(ConfigError, match="valid: openai, rule, oracle"):
        SelectConfig(packs=(packs,), reasoners=("gpt",))
    with pytest.raises(ConfigError, match="given twice"):
        SelectConfig(packs=(packs,), reasoners=("openai:gpt-4.1", "openai"), stages=_stages(model="gpt-4.1"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="no scene packs"):
        run_select(SelectConfig(packs=((tmp_path / "empty"),)), tmp_path / "out")
    # A pack without ground truth cannot feed the oracle pointer: refused before any trial runs.
    scene = packs / "p-pick" / "scene.json"
    data = json.loads(scene.read_text())
    del data["points"]
    scene.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match=r"cannot run on pack .*p-pick.*ground-truth points"):
        run_select(SelectConfig(packs=(packs,)), tmp_path / "out")
    assert not (tmp_path / "out").exists()
    # The effort applies to reasoning-model columns only; a chat-model column beside them is fine.
    cols = SelectConfig(
        packs=(packs,),
        reasoners=("openai:gpt-4.1", "openai:gpt-5-mini"),
        stages=_stages(reasoning_effort="low"),
    ).columns()
    assert [c.options.reasoning_effort for c in cols] == [None, "low"]


def _stages(**kw):
    from skillpoint.decide import StageOptions

    return StageOptions(**kw)


def test_import_loads_neither_torch_nor_mujoco():
    code = "import sys, skillpoint.bench.select; print([m for m in ('torch', 'mujoco') if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_workers_run_every_trial_once(packs, tmp_path, counting):
    write_pack(packs / "p-pick-2", "pick")
    config = SelectConfig(packs=(packs,), reasoners=("counting", "oracle"), trials=3, workers=3)
    seen = []
    results = run_select(config, tmp_path / "out", on_trial=lambda r, done, total: seen.append((done, total)))
    assert results.complete and counting.calls == 9
    assert sorted(done for done, _ in seen) == list(range(1, 19)) and {t for _, t in seen} == {18}
    keys = [
        (r["column"], r["pack"], r["trial"]) for r in map(json.loads, (tmp_path / "out" / TRIALS_FILE).open())
    ]
    assert len(keys) == len(set(keys)) == 18


def test_the_table_and_table_md_name_each_columns_pointing_error_condition(packs, tmp_path):
    """Two benches of one column under two conditions: each table says which it was."""
    from rich.console import Console

    for noise, label in (("perfect", "perfect points"), ("8+miss=0.1", "gauss 8 px + miss 10%")):
        out = tmp_path / noise
        config = SelectConfig(
            packs=(packs,), reasoners=("rule",), trials=1, stages=_stages(point_noise=noise)
        )
        results = run_select(config, out)
        console = Console(width=200, record=True)
        console.print(render_table(results))
        header = f"oracle+rule ({label}) [baseline]"
        assert header in console.export_text()
        md = (out / "table.md").read_text().splitlines()
        assert md[0] == f"| Env. | {header} Pick | {header} Insert |"


def test_a_bench_into_a_directory_another_bench_holds_is_refused(packs, tmp_path):
    from skillpoint.bench.trials import output_lock

    out = tmp_path / "out"
    config = SelectConfig(packs=(packs,), reasoners=("rule",), trials=1)
    with output_lock(out, "bench select"), pytest.raises(ConfigError, match="is in use by another bench"):
        run_select(config, out)
    assert not (out / TRIALS_FILE).exists() and not (out / RESULTS_FILE).exists()
    assert run_select(config, out).complete  # once it is free


def test_a_model_column_whose_points_were_redrawn_in_the_simulators_masks_is_a_baseline():
    """Ground-truth points under a model's reasoning are the paper's setting, not a baseline; the same
    column under mask noise reads the simulator's masks, and says so."""
    model = dict(pointer="oracle", reasoner="openai", model="gpt-4.1")
    assert not Column("oracle+openai:gpt-4.1", StageOptions(**model)).baseline
    masked = Column("oracle+openai:gpt-4.1", StageOptions(**model, point_noise="mask+miss=0.1"))
    assert masked.baseline and masked.header() == "oracle+openai:gpt-4.1 (mask + miss 10%) [baseline]"
