import json

import pytest

from skillpoint.agent import AgentConfig
from skillpoint.bench.execute import ExecuteConfig, format_table, run_execute
from skillpoint.data.collect import CollectConfig, collect
from skillpoint.errors import ConfigError

SCRIPTED = (
    "rule reasoner + scripted skills (upper bound) "
    "[oracle pointer, perfect points, segment locate, observed judge, camera ideal]"
)


def test_scripted_row_on_held_out_seeds_and_resume(tmp_path, policy_renders):
    config = ExecuteConfig(task="gear-1", episodes=1, scene_size=128)
    rows = run_execute(config, tmp_path)
    assert [r.label for r in rows] == [SCRIPTED]
    assert policy_renders == {"wrist": 0, "front": 0, "side": 0}  # no scripted skill reads them
    assert rows[0].k == rows[0].n == 1
    lines = (tmp_path / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 1 and json.loads(lines[0])["seed"] == 100_000

    # Asking for more episodes continues; nothing already done is run again.
    rows = run_execute(ExecuteConfig(task="gear-1", episodes=2, scene_size=128), tmp_path)
    seeds = [json.loads(x)["seed"] for x in (tmp_path / "episodes.jsonl").read_text().splitlines()]
    assert seeds == [100_000, 100_001] and rows[0].n == 2
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["rows"][0]["n"] == 2 and results["rows"][0]["parts"]["medium gear"]["n"] == 2
    table = format_table(rows)
    assert table[0] == ["system", "full task", "medium gear"]

    with pytest.raises(ConfigError, match="other settings"):
        run_execute(ExecuteConfig(task="gear-3", episodes=1, scene_size=128), tmp_path)


def test_a_disturbed_episode_records_what_the_disturbance_did(tmp_path):
    """Seed 100001's disturbance is due before iteration 2: the one gear of gear-1 is seated by then,
    knocked off, and picked and inserted again; the episode's line says so."""
    config = ExecuteConfig(task="gear-1", episodes=1, first_seed=100_001, disturb=1, scene_size=128)
    rows = run_execute(config, tmp_path)
    rec = rows[0].episodes[0]
    assert rec["success"] is True and rec["iterations"] == 5, rec  # pick, insert, pick, insert, done
    assert len(rec["disturbances"]) == 1 and "was knocked off the" in rec["disturbances"][0]
    assert json.loads((tmp_path / "episodes.jsonl").read_text())["disturbances"] == rec["disturbances"]


@pytest.mark.slow
def test_monolithic_row_runs_a_whole_task_checkpoint(tmp_path, train_tiny):
    config = CollectConfig(skill="task", task="gear-1", episodes=1, image_size=32)
    ckpt = train_tiny(collect(tmp_path / "task.zarr", config).path, tmp_path / "mono")
    config = ExecuteConfig(
        task="gear-1",
        episodes=1,
        monolithic=str(ckpt),
        scripted=False,
        monolithic_max_steps=12,
        scene_size=128,
    )
    rows = run_execute(config, tmp_path / "bench")
    assert [r.label for r in rows] == ["monolithic policy, no VLM"]
    rec = rows[0].episodes[0]
    assert rec["steps"] == 12 and rec["success"] is False  # two training steps do not assemble anything
    assert set(rec["parts"]) == {"medium gear"}


def test_config_needs_something_to_run():
    with pytest.raises(ConfigError, match="nothing to run"):
        ExecuteConfig(scripted=False)
    with pytest.raises(ConfigError, match="learned:DIR"):
        ExecuteConfig(skills="scripted")


def test_cli_passes_the_scene_size_and_prints_the_table(tmp_path, fake_episodes):
    """The command line's options reach the bench's config, and its table is printed (fake episodes:
    the table and the options are what is tested, not the episodes)."""
    from typer.testing import CliRunner

    from skillpoint.cli import app

    args = ["bench", "execute", "--task", "gear-1", "--episodes", "1", "--scene-size", "96"]
    result = CliRunner().invoke(app, [*args, "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert json.loads((tmp_path / "config.json").read_text())["scene_size"] == 96
    assert fake_episodes.ran == [(SCRIPTED, FIRST)]  # seed 100000 is even: the fake assembles it
    assert "scripted skills" in result.output and "1/1" in result.output


# Resume: the episode log, with the simulator faked out (each "episode" is instant and its outcome is
# fixed by its seed), so each test says exactly which (row, seed) pairs ran.

MONOLITHIC = "monolithic policy, no VLM"
FIRST = 100_000


class FakeEpisodes:
    """Stands in for `_EpisodeRunner.run`: even seeds assemble, odd ones do not; logs what ran.

    Attributes:
        ran: (row, seed) of every episode run, in order.
        interrupt_at: raise KeyboardInterrupt instead of finishing the episode with this 1-based
            number (a Ctrl-C mid-episode), or None.
    """

    def __init__(self) -> None:
        self.ran: list[tuple[str, int]] = []
        self.interrupt_at: int | None = None

    def __call__(self, row, seed):  # set on the class, so no runner argument
        if self.interrupt_at == len(self.ran) + 1:
            raise KeyboardInterrupt
        self.ran.append((row, seed))
        return {"success": seed % 2 == 0, "parts": {"medium gear": seed % 2 == 0}, "wall_s": 0.0}


@pytest.fixture
def fake_episodes(monkeypatch):
    from skillpoint.bench import execute

    fake = FakeEpisodes()
    monkeypatch.setattr(execute._EpisodeRunner, "run", fake)
    return fake


def _config(episodes, monolithic=False):
    return ExecuteConfig(task="gear-1", episodes=episodes, monolithic="mono" if monolithic else None)


def _logged(out):
    return [(r["row"], r["seed"]) for r in map(json.loads, (out / "episodes.jsonl").read_text().splitlines())]


def _results(out):
    return {r["row"]: (r["k"], r["n"]) for r in json.loads((out / "results.json").read_text())["rows"]}


def test_fewer_episodes_after_more_runs_nothing_and_counts_only_the_seeds_asked_for(tmp_path, fake_episodes):
    run_execute(_config(3), tmp_path)
    assert fake_episodes.ran == [(SCRIPTED, FIRST), (SCRIPTED, FIRST + 1), (SCRIPTED, FIRST + 2)]
    rows = run_execute(_config(1), tmp_path)
    assert len(fake_episodes.ran) == 3  # nothing ran again
    assert [e["seed"] for e in rows[0].episodes] == [FIRST] and (rows[0].k, rows[0].n) == (1, 1)
    assert _results(tmp_path) == {SCRIPTED: (1, 1)}
    rows = run_execute(_config(2), tmp_path)
    assert len(fake_episodes.ran) == 3 and (rows[0].k, rows[0].n) == (1, 2)  # seed 100001 fails


def test_a_torn_last_line_is_trimmed_and_only_its_episode_runs_again(tmp_path, fake_episodes):
    run_execute(_config(2), tmp_path)
    log = tmp_path / "episodes.jsonl"
    first, second = log.read_text().splitlines(keepends=True)
    log.write_text(first + second[: len(second) // 2])  # killed while writing seed 100001's line
    rows = run_execute(_config(3), tmp_path)
    assert fake_episodes.ran[2:] == [(SCRIPTED, FIRST + 1), (SCRIPTED, FIRST + 2)]
    assert _logged(tmp_path) == [(SCRIPTED, FIRST), (SCRIPTED, FIRST + 1), (SCRIPTED, FIRST + 2)]
    assert (rows[0].k, rows[0].n) == (2, 3)
    run_execute(_config(3), tmp_path)  # the rewritten records are whole: nothing runs a third time
    assert len(fake_episodes.ran) == 4


def test_a_duplicated_line_counts_once(tmp_path, fake_episodes):
    run_execute(_config(2), tmp_path)
    log = tmp_path / "episodes.jsonl"
    lines = log.read_text().splitlines(keepends=True)
    log.write_text("".join([*lines, lines[0]]))  # e.g. two runs into one --out at once
    rows = run_execute(_config(2), tmp_path)
    assert len(fake_episodes.ran) == 2
    assert [e["seed"] for e in rows[0].episodes] == [FIRST, FIRST + 1] and (rows[0].k, rows[0].n) == (1, 2)
    assert _results(tmp_path) == {SCRIPTED: (1, 2)}


def test_of_two_different_records_of_one_episode_the_later_wins(tmp_path, fake_episodes):
    run_execute(_config(2), tmp_path)
    log = tmp_path / "episodes.jsonl"
    first, second = map(json.loads, log.read_text().splitlines())
    assert (first["seed"], first["success"], second["success"]) == (FIRST, True, False)
    rerun = {**first, "success": False, "parts": {"medium gear": False}, "note": "the later record"}
    with log.open("a") as f:
        f.write(json.dumps(rerun) + "\n")
    rows = run_execute(_config(2), tmp_path)
    assert len(fake_episodes.ran) == 2  # nothing ran again
    assert rows[0].episodes[0] == rerun and [e["seed"] for e in rows[0].episodes] == [FIRST, FIRST + 1]
    assert (rows[0].k, rows[0].n) == (0, 2) and _results(tmp_path) == {SCRIPTED: (0, 2)}
    assert json.loads((tmp_path / "results.json").read_text())["rows"][0]["parts"]["medium gear"]["k"] == 0


def test_an_interrupt_keeps_the_finished_episodes_and_a_rerun_runs_only_the_rest(tmp_path, fake_episodes):
    def stop_after_the_second(row, seed, record):
        if (row, seed) == (SCRIPTED, FIRST):  # the second episode: both rows of seed 100000 are done
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_execute(_config(3, monolithic=True), tmp_path, on_episode=stop_after_the_second)
    assert _logged(tmp_path) == [(MONOLITHIC, FIRST), (SCRIPTED, FIRST)]
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["complete"] is False
    assert _results(tmp_path) == {MONOLITHIC: (1, 1), SCRIPTED: (1, 1)}

    fake_episodes.interrupt_at = 5  # Ctrl-C inside the fifth episode run (monolithic, seed 100002)
    with pytest.raises(KeyboardInterrupt):
        run_execute(_config(3, monolithic=True), tmp_path)
    assert fake_episodes.ran[2:] == [(MONOLITHIC, FIRST + 1), (SCRIPTED, FIRST + 1)]
    assert _results(tmp_path) == {MONOLITHIC: (1, 2), SCRIPTED: (1, 2)}

    fake_episodes.interrupt_at = None
    rows = run_execute(_config(3, monolithic=True), tmp_path)
    assert fake_episodes.ran[4:] == [(MONOLITHIC, FIRST + 2), (SCRIPTED, FIRST + 2)]
    assert [(r.k, r.n) for r in rows] == [(2, 3), (2, 3)]
    assert json.loads((tmp_path / "results.json").read_text())["complete"] is True
    assert len(_logged(tmp_path)) == len(set(_logged(tmp_path))) == 6


def test_ctrl_c_through_the_cli_exits_130_and_writes_the_results(tmp_path, fake_episodes, capsys):
    from skillpoint.cli import main

    fake_episodes.interrupt_at = 2
    args = ["bench", "execute", "--task", "gear-1", "--episodes", "2", "--out", str(tmp_path)]
    with pytest.raises(SystemExit) as stop:
        main(args)
    assert stop.value.code == 130
    assert "Traceback" not in capsys.readouterr().err
    assert _logged(tmp_path) == [(SCRIPTED, FIRST)] and _results(tmp_path) == {SCRIPTED: (1, 1)}


def test_a_log_without_its_config_or_with_other_settings_is_refused(tmp_path, fake_episodes):
    run_execute(_config(1), tmp_path)
    with pytest.raises(ConfigError, match=r"max_iterations: 12 there, 3 now"):
        run_execute(ExecuteConfig(task="gear-1", episodes=1, agent=AgentConfig(max_iterations=3)), tmp_path)
    (tmp_path / "config.json").unlink()
    with pytest.raises(ConfigError, match=r"episodes\.jsonl but no config\.json"):
        run_execute(_config(1), tmp_path)
    assert len(fake_episodes.ran) == 1


def test_the_console_table_names_each_rows_condition_in_its_brackets(tmp_path, fake_episodes):
    """Rich must not read ``[oracle pointer, gauss 8 px, segment locate]`` as markup: two conditions
    print two rows that say which is which."""
    from typer.testing import CliRunner

    from skillpoint.cli import app

    args = ["bench", "execute", "--task", "gear-1", "--episodes", "1", "--out", str(tmp_path)]
    noises = ["--point-noise", "perfect", "--point-noise", "8"]
    result = CliRunner().invoke(app, [*args, *noises], env={"COLUMNS": "250"})
    assert result.exit_code == 0, result.output
    for condition in ("perfect points", "gauss 8 px"):
        assert (
            f"[oracle pointer, {condition}, segment locate, observed judge, camera ideal]" in result.output
        ), result.output


@pytest.mark.parametrize("count", [9, -1])
def test_a_disturb_count_outside_0_to_5_is_refused_before_any_episode(tmp_path, capsys, count):
    """Not every loop episode recorded as failed (9), nor silently no disturbance (-1)."""
    from skillpoint.cli import main

    with pytest.raises(ConfigError, match=r"disturb must be in \[0, 5\]"):
        ExecuteConfig(task="gear-1", disturb=count)
    args = ["bench", "execute", "--task", "gear-1", "--episodes", "1", "--disturb", str(count)]
    with pytest.raises(SystemExit) as stop:
        main([*args, "--out", str(tmp_path / "b")])
    err = capsys.readouterr().err.strip().splitlines()
    assert stop.value.code == 2 and len(err) == 1 and "[0, 5]" in err[0], err
    assert not (tmp_path / "b" / "episodes.jsonl").exists()


def test_results_count_the_episodes_that_went_unstable(tmp_path, monkeypatch):
    from skillpoint.bench import execute

    def run(self, row, seed):
        record = {"success": False, "parts": {"medium gear": False}, "wall_s": 0.0}
        if seed == FIRST + 1:
            record["error"] = "SimulationError: the simulation went unstable during step 9 (t=0.90 s): ..."
        elif seed == FIRST + 2:
            record["error"] = "PolicyError: the pick policy output a NaN"
        return record

    monkeypatch.setattr(execute._EpisodeRunner, "run", run)
    run_execute(_config(3), tmp_path)
    (row,) = json.loads((tmp_path / "results.json").read_text())["rows"]
    assert (row["n"], row["errors"], row["unstable"]) == (3, 2, 1)


def test_each_skill_is_judged_by_both_judges_and_the_table_counts_their_agreement(tmp_path):
    """The observed judge decides, the simulator witnesses and scores; every skill's two answers are
    in the episode's line, and results.json and the confusion table count them."""
    from rich.console import Console

    from skillpoint.bench.execute import render_judges

    config = ExecuteConfig(task="gear-1", episodes=1, scene_size=256)
    rows = run_execute(config, tmp_path)
    rec = rows[0].episodes[0]
    assert rec["judges"] == [["pick", True, True, True], ["insert", True, True, True]]
    assert rec["judged"] == {"observed": True, "sim": True} and rec["done_unassembled"] is False
    summary = json.loads((tmp_path / "results.json").read_text())["rows"][0]
    assert summary["judge"] == "observed" and summary["done_unassembled"] == 0
    assert summary["judges"]["skills"]["pick"] == {
        "n": 1,
        "agree": 1,
        "false_success": 0,
        "false_failure": 0,
        "holding_differs": 0,
        "sim_success": 1,
    }
    assert summary["judges"]["final"] == {"n": 1, "false_assembled": 0, "missed_assembled": 0}
    console = Console(record=True, width=200)
    console.print(render_judges(rows))
    text = console.export_text()
    assert "observed judge vs simulator" in text and "insert" in text and "1/1 (100%)" in text
