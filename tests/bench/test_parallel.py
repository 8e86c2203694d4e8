"""Episodes, trials and candidate demonstrations on worker processes or Ray give the serial results.

Each job seeds itself from its own seed, and the callers put the results back in seed order, so the
comparisons here are exact: every logged field of `bench execute` but its wall time, every trial of
`evaluate_skill`, every byte of a collected zarr store.
"""

import hashlib
import json
import sys
from pathlib import Path

import pytest

from skillpoint.agent import AgentConfig
from skillpoint.bench.execute import ExecuteConfig, run_execute
from skillpoint.data.collect import CollectConfig, collect
from skillpoint.parallel import Job, run_jobs
from skillpoint.skills.evaluate import evaluate_skill
from skillpoint.skills.handover import HandoverNoise
from skillpoint.skills.scripted import ScriptedSkill

# Points anywhere in the part's mask, 30 % of them missed, drawn per episode from its seed: the three
# episodes go differently (iterations, how they end, invalid decisions), so a record put on the wrong
# seed, or noise drawn from anything but the episode's seed, shows.
SCRIPTED = (
    "rule reasoner + scripted skills (upper bound) "
    "[oracle pointer, mask + miss 30%, segment locate, observed judge, camera ideal]"
)
EXECUTE = ExecuteConfig(
    task="gear-1",
    episodes=3,
    scene_size=96,
    noises=("mask+miss=0.3",),
    agent=AgentConfig(max_iterations=5),
)
SEEDS = [100_000, 100_001, 100_002]
# +-3.5 cm of Move noise: the expert's picks on seeds 0 and 1 fail (no gear within its reach; seen in
# a serial run), seeds 2 and 3 succeed.
COLLECT = CollectConfig(skill="pick", episodes=2, image_size=32, noise=HandoverNoise(xy_m=0.035))


def _episodes(out: Path) -> dict[tuple[str, int], dict]:
    """(row, seed) -> the logged record without its wall time."""
    records = map(json.loads, (out / "episodes.jsonl").read_text().splitlines())
    return {(r["row"], r["seed"]): {k: v for k, v in r.items() if k != "wall_s"} for r in records}


def _files(store: Path) -> dict[str, str]:
    """Every file of a store, relative path -> SHA-256 of its bytes."""
    return {
        str(p.relative_to(store)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(store.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def serial_execute(tmp_path_factory) -> dict[tuple[str, int], dict]:
    """The three scripted gear-1 episodes, run in this process (the reference)."""
    out = tmp_path_factory.mktemp("serial")
    run_execute(EXECUTE, out)
    episodes = _episodes(out)
    assert sorted(episodes) == [(SCRIPTED, s) for s in SEEDS]
    outcomes = {
        json.dumps({k: v for k, v in r.items() if k != "seed"}, sort_keys=True) for r in episodes.values()
    }
    assert len(outcomes) == 3  # no two episodes alike: the comparisons below can tell them apart
    return episodes


@pytest.mark.slow
def test_bench_execute_on_two_workers_logs_what_a_serial_run_logs(tmp_path, serial_execute):
    rows = run_execute(EXECUTE, tmp_path, workers=2)
    assert _episodes(tmp_path) == serial_execute
    assert [e["seed"] for e in rows[0].episodes] == SEEDS  # the table is in seed order, not finish order


@pytest.mark.slow
def test_bench_execute_and_collect_on_a_local_ray_give_the_serial_results(tmp_path, serial_execute):
    ray = pytest.importorskip("ray", reason="Ray is the optional extra: pip install 'skillpoint[ray]'")
    serial = collect(tmp_path / "serial.zarr", COLLECT)
    try:
        run_execute(EXECUTE, tmp_path / "execute", ray="local")  # starts a private local Ray instance
        assert ray.is_initialized()
        # each candidate seed is a Ray task; Ray returns the steps, this process commits them
        on_ray = collect(tmp_path / "ray.zarr", COLLECT, ray="local")
    finally:
        ray.shutdown()
    assert _episodes(tmp_path / "execute") == serial_execute
    assert on_ray.episode_seeds.tolist() == serial.episode_seeds.tolist() == [2, 3]
    assert _files(tmp_path / "ray.zarr") == _files(tmp_path / "serial.zarr")


@pytest.mark.slow
def test_gear_3_with_disturbances_on_two_reused_workers_logs_what_a_serial_run_logs(tmp_path):
    """Six gear-3 episodes, one disturbance each, 8 px pointing error, on two workers: each worker
    runs three episodes in the same env, runner and skills (`bench.execute._RUNNERS`), so state left
    by one episode (the disturbance schedule's draws, the noise's call count, torch's RNG, a settled
    physics state) would show in the next one's record. Slow: 6.5 minutes on a shared 2-core machine."""
    config = ExecuteConfig(task="gear-3", episodes=6, scene_size=96, disturb=1, noises=("8",))
    run_execute(config, tmp_path / "serial")
    serial = _episodes(tmp_path / "serial")
    notes = [r["disturbances"] for r in serial.values()]
    assert len(serial) == 6 and all(len(n) == 1 for n in notes)
    assert len({n[0] for n in notes}) == 6  # six different disturbances: a record on the wrong seed shows
    run_execute(config, tmp_path / "parallel", workers=2)
    assert _episodes(tmp_path / "parallel") == serial


DIED = "its worker process died twice (killed, or out of memory); recorded as failed"


@pytest.mark.slow
def test_a_job_that_kills_its_worker_fails_after_one_retry_and_the_others_finish(tmp_path):
    """Two workers: a and b start together; b kills its worker while a is still running (a waits for
    b to start, then lingers 20 s on its first run; b waits for a to start, then dies). So a is in
    flight at the crash and c and d have not started: the counts of runs below are exact."""
    attempts = tmp_path / "attempts.txt"
    timing = {"a": {"wait_for": "b", "linger_s": 20.0}, "b": {"wait_for": "a"}}
    jobs = [
        Job(
            "mocks.parallel_jobs:echo_or_die",
            {"key": k, "die": "b", "attempts": str(attempts), **timing.get(k, {})},
            (k,),
        )
        for k in "abcd"
    ]
    results = {job.key[0]: result for job, result in run_jobs(jobs, workers=2)}
    assert results == {"a": {"key": "a"}, "b": {"error": DIED}, "c": {"key": "c"}, "d": {"key": "d"}}
    tried = attempts.read_text().split()
    assert tried.count("b") == 2  # its first run and one retry, alone in a fresh worker
    # a, in flight beside it when the pool broke, runs once more (it cannot be told from the killer);
    # c and d, not started then, run once, on the fresh pool
    assert {k: tried.count(k) for k in "acd"} == {"a": 2, "c": 1, "d": 1}


def test_a_job_runs_on_one_torch_thread_in_this_process_too_and_the_threads_come_back():
    # A policy's actions differ in the last bits between 1 and 2 threads; serial and parallel runs
    # agree only if every job, wherever it runs, has one.
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        results = [r for _, r in run_jobs([Job("mocks.parallel_jobs:torch_threads")] * 2, workers=1)]
        assert results == [{"threads": 1}, {"threads": 1}]
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


@pytest.mark.slow
def test_evaluate_skill_on_two_workers_gives_the_serial_trials():
    # With +-3.5 cm of Move noise the scripted pick misses seed 100001 (no gear within its 3.5 cm
    # reach) and grasps the small gear on seed 100002 (seen in a serial run): a result put back on
    # the wrong seed, or a start state drawn from anything but the trial's seed, changes the rows.
    kwargs = {"first_seed": 100_001, "noise": HandoverNoise(xy_m=0.035), "image_size": 32}
    serial = evaluate_skill("pick", {"scripted": ScriptedSkill("pick")}, 2, **kwargs)
    finished = []
    parallel = evaluate_skill(
        "pick",
        {"scripted": ScriptedSkill("pick")},
        2,
        workers=2,
        on_trial=lambda *trial: finished.append(trial),
        **kwargs,
    )
    assert vars(serial["scripted"]) == {
        "name": "scripted",
        "start": "handover",
        "seeds": [100_001, 100_002],
        "success": [False, True],
        "notes": ["the gripper closed on nothing: no part is held", "holding the small gear"],
        "skipped": [],
        "errors": [],
    }
    assert vars(parallel["scripted"]) == vars(serial["scripted"])
    assert sorted(finished) == [("scripted", 100_001, False), ("scripted", 100_002, True)]


@pytest.mark.slow
def test_collect_on_two_workers_writes_the_serial_store_byte_for_byte_and_resumes(tmp_path):
    # The workers try seeds 0-1 (both fail), then 2-3, and commit in seed order.
    config = COLLECT
    serial = collect(tmp_path / "serial.zarr", config)
    assert serial.episode_seeds.tolist() == [2, 3]
    progress = []
    parallel = collect(
        tmp_path / "parallel.zarr", config, workers=2, on_episode=lambda *p: progress.append(p)
    )
    assert parallel.episode_seeds.tolist() == [2, 3]
    assert progress == [(1, 2), (2, 2)]
    assert _files(tmp_path / "parallel.zarr") == _files(tmp_path / "serial.zarr")

    # Resume: one episode serially (seed 2), then on workers up to two (seeds 3 and 4 tried, 3 kept).
    collect(tmp_path / "resumed.zarr", CollectConfig(**{**vars(config), "episodes": 1}))
    resumed = collect(tmp_path / "resumed.zarr", config, workers=2)
    assert resumed.episode_seeds.tolist() == [2, 3]
    assert _files(tmp_path / "resumed.zarr") == _files(tmp_path / "serial.zarr")


# --- Ray, faked (the optional extra is not installed in the suite) --------------------------------


def _echo_jobs(attempts):
    return [
        Job("mocks.parallel_jobs:echo_or_die", {"key": k, "die": "", "attempts": str(attempts)}, (k,))
        for k in "ab"
    ]


def test_a_ray_cluster_that_cannot_be_reached_is_a_config_error_saying_what_to_do(tmp_path, monkeypatch):
    from mocks.fake_ray import FakeRay
    from skillpoint.errors import ConfigError

    fake = FakeRay(init_error=ConnectionError("could not find any running Ray instance"))
    monkeypatch.setitem(sys.modules, "ray", fake)
    with pytest.raises(ConfigError) as refused:
        list(run_jobs(_echo_jobs(tmp_path / "attempts.txt"), ray="10.0.0.9:6379"))
    assert str(refused.value) == (
        "cannot connect to the Ray cluster at '10.0.0.9:6379' (could not find any running Ray instance); "
        "start one with 'ray start --head' (then --ray auto), or use --ray local for a private one"
    )
    assert fake.addresses == ["10.0.0.9:6379"] and not (tmp_path / "attempts.txt").exists()


def test_the_cli_reports_an_unreachable_ray_cluster_in_one_line(tmp_path, monkeypatch, capsys):
    from mocks.fake_ray import FakeRay
    from skillpoint.cli import main

    monkeypatch.setitem(sys.modules, "ray", FakeRay(init_error=ConnectionError("refused")))
    args = ["bench", "execute", "--task", "gear-1", "--episodes", "1", "--ray", "10.0.0.9:6379"]
    with pytest.raises(SystemExit) as stop:
        main([*args, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert stop.value.code == 2 and len(err) == 1
    assert err[0].startswith("error: cannot connect to the Ray cluster at '10.0.0.9:6379' (refused)")


def test_ray_address_in_the_environment_overrides_workers(tmp_path, monkeypatch):
    from mocks.fake_ray import FakeRay
    from skillpoint import parallel

    fake = FakeRay()
    monkeypatch.setitem(sys.modules, "ray", fake)
    monkeypatch.setenv("RAY_ADDRESS", "ray://head:10001")

    def no_local_pool(workers):
        raise AssertionError("a local process pool was started although $RAY_ADDRESS is set")

    monkeypatch.setattr(parallel, "_pool", no_local_pool)
    results = {job.key: r for job, r in run_jobs(_echo_jobs(tmp_path / "attempts.txt"), workers=2)}
    assert results == {("a",): {"key": "a"}, ("b",): {"key": "b"}}
    assert fake.addresses == ["ray://head:10001"] and fake.tasks == 2
    # an explicit --ray wins over the environment
    fake2 = FakeRay()
    monkeypatch.setitem(sys.modules, "ray", fake2)
    list(run_jobs(_echo_jobs(tmp_path / "attempts.txt"), workers=2, ray="local"))
    assert fake2.addresses == ["local"]
