"""Experiment 2: does the loop with learned primitives assemble where one monolithic policy does not?

Rows, all on the same held-out seeds: (a) the proposed system, a reasoner choosing primitives that
learned skills execute; (b) the monolithic baseline, one policy of the same architecture trained on
whole-task demonstrations (several checkpoints may be compared: the paper's budget, more steps, more
demonstrations); (c) the same reasoner with scripted skills (the upper bound of execution). Rows (a)
and (c) are repeated for every pointing-error condition (`skillpoint.perception.noise`): perfect
points, Gaussian pixel error, points anywhere in the part's mask, misses and confusions. Every row's
label and its ``results.json`` entry say what produced it: the pointer, the error condition, the
locate mode, the reasoner, and whether a baseline did. Episodes run in this process, in local worker
processes (``workers``) or on Ray, with the same results for the same seeds. Each episode's outcome
is appended to ``episodes.jsonl`` as soon as it ends (`skillpoint.bench.trials.TrialLog`, keyed by
(row, seed)), so an interrupted bench continues where it stopped; ``results.json`` holds the summary
table of the requested seeds. With a robot link (``--robot``) the loop's rows run on a served
simulator, one episode at a time: each episode starts with a handshake and a reset to its seed (over
the privileged channel, which also scores it); a robot fault fails that episode with its reason, and
the bench goes on with the next.
"""

from __future__ import annotations

import contextlib
import json
import re
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import torch

from skillpoint.agent import AgentConfig
from skillpoint.bench.monolithic import MONOLITHIC_MAX_STEPS, MonolithicPolicy
from skillpoint.bench.trials import TrialLog, output_lock, settings_diff, stored_settings, write_json
from skillpoint.errors import ConfigError, SkillpointError
from skillpoint.parallel import Job, run_jobs
from skillpoint.policy.view import checkpoint_image_size
from skillpoint.remote.link import RobotLink
from skillpoint.report.rerun_log import RerunRecorder, require_rerun
from skillpoint.seeds import Split, check_range, start_of
from skillpoint.sensor import CAMERA_WHERE_SERVED, CameraSetup
from skillpoint.session import Session, SimSession, begin_episode, check_disturb, session_agent, shared_env
from skillpoint.sim import constants as C
from skillpoint.sim.env import GearAssemblyEnv
from skillpoint.sim.tasks import get_task
from skillpoint.stages import JUDGE_LABELS, LEARNED_LABEL, LOCATE_LABELS, StageOptions
from skillpoint.stats import format_rate, median, wilson_interval

System = Literal["learned", "monolithic", "scripted"]


@dataclass(frozen=True)
class RowSpec:
    """One row of the table: a system, and for the loop's rows the pointing-error condition.

    Attributes:
        system: ``learned`` (the proposed system), ``monolithic`` (the baseline) or ``scripted``.
        label: the row's name in the table and the log.
        stages: the loop's Stage 1 / Stage 2 (None for the monolithic policy: no VLM).
        checkpoint: the monolithic policy's checkpoint.
    """

    system: System
    label: str
    stages: StageOptions | None = None
    checkpoint: str | None = None

    def meta(self, skills: str | None) -> dict[str, Any]:
        """What produced the row (JSON-ready): system, pointer, noise, locate, reasoner, baseline."""
        if self.stages is None:
            return {"system": self.system, "checkpoint": self.checkpoint, "baseline": True}
        o = self.stages
        return {
            "system": self.system,
            "skills": skills if self.system == "learned" else "scripted",
            "pointer": o.pointer,
            "pointer_model": o.settings()["pointer_model"],
            "point_noise": o.point_noise,
            "point_noise_label": o.noise_label(),
            "locate": o.locate,
            "locate_label": LOCATE_LABELS[o.locate],
            "judge": o.judge,
            "reasoner": o.reasoner,
            "model": o.model if o.uses_model else None,
            # a baseline produced the row: a non-model stage, the simulator's truth, the scripted skills
            "baseline": o.baseline or self.system == "scripted",
            "reads_truth": [*o.reads_truth, *(["the scripted skills"] if self.system == "scripted" else [])],
        }


@dataclass(frozen=True)
class ExecuteConfig:
    """What experiment 2 runs.

    Attributes:
        task: simulated task variant.
        episodes: held-out episodes per row.
        split: the seed split the episodes are from (`skillpoint.seeds`): ``dev`` (development) or
            ``test`` (the sealed split, final tables only); every seed must lie in it.
        first_seed: seed of the first episode (the same seeds for every row); default, the split's
            first.
        stages: the proposed system's Stage 1 / Stage 2 (its ``point_noise`` is set per row).
        noises: pointing-error conditions (`skillpoint.perception.noise.PointNoise.parse` specs); the
            loop's rows are repeated for each, on the same seeds.
        skills: ``learned:DIR`` for row (a), or None to leave it out.
        monolithic: whole-task policy checkpoints for row (b), each ``CKPT`` or ``NAME=CKPT``.
        scripted: include row (c).
        agent: the loop's settings (iteration budget, ...).
        monolithic_max_steps: control-step budget of the monolithic policy.
        scene_size: scene camera size for the VLM images.
        disturb: seeded disturbances per loop episode (a seated gear knocked off, a table gear
            moved; `skillpoint.sim.disturb`); 0: none. The monolithic policy gets none.
        link: the robot the loop's rows run on: the simulator in this process, or a served one.
        camera: the simulated scene camera's noise profile and calibration error
            (`skillpoint.sensor.CameraSetup`); every loop row carries its label.
        rerun: a folder to log each loop episode to as a Rerun recording
            (``<row>-<seed>.rrd``, `skillpoint.report.rerun_log`), or None.
    """

    task: str = "gear-3"
    episodes: int = 50
    split: Split = "dev"
    first_seed: int | None = None
    stages: StageOptions = field(default_factory=StageOptions)
    noises: tuple[str, ...] = ("perfect",)
    skills: str | None = None
    monolithic: tuple[str, ...] = ()
    scripted: bool = True
    agent: AgentConfig = field(default_factory=AgentConfig)
    monolithic_max_steps: int = MONOLITHIC_MAX_STEPS
    scene_size: int = 256
    disturb: int = 0
    link: RobotLink = field(default_factory=RobotLink)
    camera: CameraSetup = field(default_factory=CameraSetup)
    rerun: Path | None = None

    def __post_init__(self) -> None:
        if self.rerun is not None:
            require_rerun()
        if self.episodes < 1:
            raise ConfigError(f"episodes must be >= 1, got {self.episodes}")
        if self.split == "train":
            raise ConfigError("the train split's scenes are the demonstrations': benches use dev or test")
        if self.first_seed is None:
            object.__setattr__(self, "first_seed", start_of(self.split))
        check_range(self.first_seed, self.episodes, self.split)
        if self.link.remote and self.monolithic:
            raise ConfigError(
                "--robot runs the loop's rows on the served robot; the monolithic baseline runs on the "
                "simulator in this process: leave out --monolithic, or --robot"
            )
        check_disturb(self.disturb)
        if self.link.remote and not self.camera.ideal:
            raise ConfigError(CAMERA_WHERE_SERVED)
        if self.skills is not None and not self.skills.startswith("learned:"):
            raise ConfigError(f"skills must be learned:DIR for the proposed row, got {self.skills!r}")
        if self.monolithic is None:
            object.__setattr__(self, "monolithic", ())
        elif isinstance(self.monolithic, str):
            object.__setattr__(self, "monolithic", (self.monolithic,))
        if not self.skills and not self.monolithic and not self.scripted:
            raise ConfigError(
                "nothing to run: give --skills learned:DIR, --monolithic CKPT or keep --scripted"
            )
        if not self.noises:
            raise ConfigError("give at least one pointing-error condition (e.g. --point-noise perfect)")
        specs = tuple(replace(self.stages, point_noise=n).point_noise for n in self.noises)  # validated
        if len(set(specs)) != len(specs):
            raise ConfigError(f"pointing-error conditions repeat: {list(self.noises)}")
        object.__setattr__(self, "noises", specs)

    def row_specs(self) -> list[RowSpec]:
        """The rows, in table order: the learned rows (one per condition), monolithic, scripted."""
        o = self.stages
        reasoner = f"{o.reasoner} reasoner" + (f" ({o.model})" if o.uses_model else "")

        def loop_rows(system: System, what: str) -> list[RowSpec]:
            rows = []
            for noise in self.noises:
                stages = replace(o, point_noise=noise)
                stage1 = LEARNED_LABEL if o.pointer == "learned" else f"{o.pointer} pointer"
                where = f"{stage1}, {stages.noise_label()}, {LOCATE_LABELS[o.locate]}"
                where += f", {JUDGE_LABELS[o.judge]}, camera {self.camera.label()}"
                if self.disturb:
                    where += f", {self.disturb} disturbance" + ("s" if self.disturb > 1 else "")
                rows.append(RowSpec(system, f"{reasoner} + {what} [{where}]", stages))
            return rows

        rows = loop_rows("learned", "learned skills") if self.skills else []
        for entry in self.monolithic:
            name, sep, ckpt = entry.partition("=")
            label = f"monolithic policy, no VLM ({name})" if sep else "monolithic policy, no VLM"
            rows.append(RowSpec("monolithic", label, None, ckpt if sep else name))
        if self.scripted:
            rows += loop_rows("scripted", "scripted skills (upper bound)")
        return rows

    def rows(self) -> list[str]:
        """Row labels, in table order."""
        return [r.label for r in self.row_specs()]

    def to_json(self) -> dict[str, Any]:
        """JSON form (the resume check compares it)."""
        data = asdict(self)
        data["stages"] = {k: v for k, v in self.stages.settings().items() if not k.startswith("point_noise")}
        data["noises"] = list(self.noises)
        data["monolithic"] = list(self.monolithic)
        data.update(data.pop("agent"))  # the loop's settings at the top level, as the CLI names them
        link = data.pop("link")
        if self.link.remote:  # the robot is part of what ran (its timeout is not); in process: as before
            data["robot"] = link["robot"]
        data.pop("episodes")
        data.pop("split")  # the seeds say it (`split_of(first_seed)`); a bench from before splits resumes
        data.pop("rerun")  # where episodes are also logged is not what they measure
        return data


@dataclass
class Row:
    """Outcomes of one row."""

    label: str
    episodes: list[dict[str, Any]] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def k(self) -> int:
        """Fully assembled episodes."""
        return sum(bool(e["success"]) for e in self.episodes)

    @property
    def n(self) -> int:
        """Episodes run."""
        return len(self.episodes)

    def parts(self) -> dict[str, tuple[int, int]]:
        """Part label -> (seated count, episodes)."""
        out: dict[str, tuple[int, int]] = {}
        for e in self.episodes:
            for label, ok in e["parts"].items():
                k, n = out.get(label, (0, 0))
                out[label] = (k + bool(ok), n + 1)
        return out

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary."""
        lo, hi = wilson_interval(self.k, self.n) if self.n else (0.0, 1.0)
        return {
            "row": self.label,
            **self.meta,
            "k": self.k,
            "n": self.n,
            "rate": self.k / self.n if self.n else None,
            "wilson95": [lo, hi],
            "parts": {
                p: {"k": k, "n": n, "wilson95": list(wilson_interval(k, n))}
                for p, (k, n) in self.parts().items()
            },
            "errors": sum(1 for e in self.episodes if e.get("error")),
            # of those, the simulator went unstable (`skillpoint.errors.SimulationError`)
            "unstable": sum(
                1 for e in self.episodes if str(e.get("error", "")).startswith("SimulationError")
            ),
            "median_wall_s": _median([e["wall_s"] for e in self.episodes if "wall_s" in e]),
            "median_iterations": _median([e["iterations"] for e in self.episodes if "iterations" in e]),
            # episodes that ended on an accepted done while the task was not assembled (the scorer's truth)
            "done_unassembled": sum(bool(e.get("done_unassembled")) for e in self.episodes),
            "judges": self.judge_agreement(),
        }

    def judge_agreement(self) -> dict[str, Any]:
        """The observed judge against the simulator's, over every skill of the row's episodes.

        Per skill: ``agree`` (same success), ``false_success`` (observed says it worked, the simulator
        says not), ``false_failure`` (the reverse), ``holding_differs`` (they name another held part),
        ``sim_success`` (the simulator says it worked: the skill's success) and ``n``; ``final``
        counts the episodes whose end state the observed judge calls assembled where the simulator
        does not (``false_assembled``) and the reverse (``missed_assembled``).
        """
        per: dict[str, dict[str, int]] = {}
        for e in self.episodes:
            for skill, observed, sim, same_holding in e.get("judges", []):
                c = per.setdefault(
                    skill,
                    {
                        "n": 0,
                        "agree": 0,
                        "false_success": 0,
                        "false_failure": 0,
                        "holding_differs": 0,
                        "sim_success": 0,
                    },
                )
                c["n"] += 1
                c["sim_success"] += bool(sim)
                c["agree"] += observed == sim
                c["false_success"] += observed and not sim
                c["false_failure"] += sim and not observed
                c["holding_differs"] += not same_holding
        judged = [e["judged"] for e in self.episodes if {"observed", "sim"} <= set(e.get("judged", {}))]
        return {
            "skills": per,
            "final": {
                "n": len(judged),
                "false_assembled": sum(j["observed"] and not j["sim"] for j in judged),
                "missed_assembled": sum(j["sim"] and not j["observed"] for j in judged),
            },
        }


def _median(values: list[float]) -> float | None:
    return median(values) if values else None


class _EpisodeRunner:
    """Runs one row's episode on a seed; keeps its sessions (one env per image size), skills and policies.

    A loop row runs on a `skillpoint.session.Session`: the simulator in this process (one
    `SimSession` per skills spec, sharing the envs), or the served robot.
    """

    def __init__(self, config: ExecuteConfig) -> None:
        self.config = config
        self.rows = {r.label: r for r in config.row_specs()}
        self.envs: dict[int, GearAssemblyEnv] = {}  # policy size -> env, shared by the sessions
        self.sessions: dict[str, Session] = {}  # skills spec -> its session (one, served)
        self.monolithic: dict[str, MonolithicPolicy] = {}

    def _env(self, size: int) -> GearAssemblyEnv:
        """The monolithic policy's env at policy-camera ``size`` (shared with the loop's sessions)."""
        cfg = self.config
        env = shared_env(self.envs, cfg.task, cfg.scene_size, size, cfg.camera)
        env.render_policy_cameras = True
        return env

    def _session(self, spec: str) -> Session:
        """The session of skills ``spec``: the served robot's (one for every spec), or a `SimSession`."""
        cfg = self.config
        if cfg.link.remote:
            from skillpoint.remote.loop import RemoteSession

            if "served" not in self.sessions:
                self.sessions["served"] = RemoteSession(cfg.link)
            return self.sessions["served"]
        if spec not in self.sessions:
            self.sessions[spec] = SimSession(cfg.task, cfg.scene_size, spec, cfg.camera, envs=self.envs)
        return self.sessions[spec]

    def close(self) -> None:
        for session in self.sessions.values():
            session.close()  # a served robot's server holds it
        self.sessions.clear()
        for env in self.envs.values():
            env.close()

    def _loop(self, spec: str, stages: StageOptions, seed: int, label: str) -> tuple[Any, Any, Session]:
        """One loop episode on the session of ``spec``, started on ``seed``; (result, events, session)."""
        from skillpoint.remote.loop import needs_of

        cfg = self.config
        session = self._session(spec)
        # the scorer reads the simulator: every bench episode needs the privileged channel
        needs = ["the bench's scorer", *needs_of(stages, spec, cfg.disturb)] if cfg.link.remote else ()
        seed, skills, events = begin_episode(
            session,
            spec,
            seed=seed,
            disturb=cfg.disturb,
            task=cfg.task,
            scene_size=cfg.scene_size,
            needs=needs,
        )
        with self._rerun(label, seed) as recorder:
            agent = session_agent(session, stages, skills, cfg.agent, recorder, events, seed)
            return agent.run(), events, session

    @contextlib.contextmanager
    def _rerun(self, label: str, seed: int) -> Iterator[RerunRecorder | None]:
        """The episode's Rerun recorder (``<row>-<seed>.rrd`` in ``config.rerun``), or None; closed after."""
        if self.config.rerun is None:
            yield None
            return
        slug = re.sub(r"[^A-Za-z0-9]+", "-", label).strip("-")[:100]
        meta = {"task": self.config.task, "seed": seed, "row": label, "split": self.config.split}
        recorder = RerunRecorder(Path(self.config.rerun) / f"{slug}-{seed}.rrd", meta)
        try:
            yield recorder
        finally:
            recorder.close()

    def run(self, label: str, seed: int) -> dict[str, Any]:
        """One episode of row ``label`` on ``seed``: success, per-part status and what it took.

        An episode that fails with a project error (the simulator went unstable, a policy gave NaN, a
        checkpoint does not fit the cameras) is a failed episode with its ``error``, not a crash.
        """
        cfg, row = self.config, self.rows[label]
        t = time.perf_counter()
        parts = {C.PARTS[g].label: False for g in get_task(cfg.task).gears}
        try:
            if row.system == "monolithic":
                assert row.checkpoint is not None
                if row.checkpoint not in self.monolithic:
                    self.monolithic[row.checkpoint] = MonolithicPolicy(
                        Path(row.checkpoint), max_steps=cfg.monolithic_max_steps
                    )
                env = self._env(checkpoint_image_size(row.checkpoint))
                env.reset(seed=seed)
                torch.manual_seed(seed)  # the policy's sampling noise, as in `skillpoint run`
                success, parts, steps = self.monolithic[row.checkpoint].run(env)
                return {"success": success, "parts": parts, "steps": steps, "wall_s": time.perf_counter() - t}
            spec = cfg.skills if row.system == "learned" and cfg.skills else "scripted"
            assert row.stages is not None
            result, events, session = self._loop(spec, row.stages, seed, label)
        except SkillpointError as exc:
            return {
                "success": False,
                "parts": parts,
                "error": f"{type(exc).__name__}: {exc}",
                "wall_s": time.perf_counter() - t,
            }
        record = {
            "success": result.success,
            "parts": dict(result.part_status),
            "iterations": len(result.steps),
            "ended_by": result.ended_by,
            "failed_skills": sum(s.outcome == "failed" for s in result.steps),
            "invalid": sum(s.outcome == "invalid" for s in result.steps),
            "done_unassembled": result.ended_by == "done" and not result.success,
            "judged": dict(result.judged),
            # each skill's outcome by both judges: (skill, observed success, sim success, same holding)
            "judges": [
                [
                    s.decision.skill,
                    s.judges["observed"]["success"],
                    s.judges["sim"]["success"],
                    s.judges["observed"]["holding"] == s.judges["sim"]["holding"],
                ]
                for s in result.steps
                if s.decision is not None and {"observed", "sim"} <= set(s.judges)
            ],
            "wall_s": time.perf_counter() - t,
        }
        if events is not None:
            record["disturbances"] = events.notes()
        if cfg.link.remote:
            record["robot_server"] = session.robot.server_id  # type: ignore[attr-defined]
        if result.ended_by == "error" and result.steps:
            record["error"] = result.steps[-1].error
        return record


_RUNNERS: dict[str, _EpisodeRunner] = {}
"""One runner per bench configuration in each process (a worker keeps its envs and policies)."""


def run_episode_job(config: ExecuteConfig, row: str, seed: int) -> dict[str, Any]:
    """One episode, in whichever process runs it (`skillpoint.parallel.Job` target)."""
    key = json.dumps(config.to_json(), sort_keys=True, default=str)
    if key not in _RUNNERS:
        _RUNNERS[key] = _EpisodeRunner(config)
    return _RUNNERS[key].run(row, seed)


CONFIG_FILE = "config.json"
EPISODES_FILE = "episodes.jsonl"
RESULTS_FILE = "results.json"

EpisodeKey = tuple[str, int]
"""(row label, seed): an episode's identity in ``episodes.jsonl``."""


def _episode_key(record: Mapping[str, Any]) -> EpisodeKey:
    return (str(record["row"]), int(record["seed"]))


def _open_output(out: Path, config: ExecuteConfig) -> TrialLog[EpisodeKey]:
    """Create ``config.json`` or check the request against it; open the episode log.

    Raises:
        ConfigError: ``out`` holds a bench with other settings, an unreadable ``config.json``, or
            episodes without their ``config.json``.
    """
    wanted = json.loads(json.dumps(config.to_json()))
    stored = stored_settings(out, CONFIG_FILE, EPISODES_FILE)
    if stored is None:
        write_json(out / CONFIG_FILE, wanted)
    elif stored != wanted:
        raise ConfigError(
            f"{out} holds an execute bench with other settings ({settings_diff(stored, wanted)}); "
            f"use another --out, or rerun with the settings in {out / CONFIG_FILE}"
        )
    return TrialLog(out / EPISODES_FILE, _episode_key)


def run_execute(
    config: ExecuteConfig,
    out: str | Path,
    on_episode: Callable[[str, int, dict[str, Any]], None] | None = None,
    workers: int = 1,
    ray: str | None = None,
) -> list[Row]:
    """Run (or continue) experiment 2 into ``out``; returns the rows.

    Each finished episode is appended to ``episodes.jsonl`` (fsynced) before the next one starts.
    A rerun into the same ``out`` runs only the (row, seed) pairs the log lacks: an interrupted
    bench continues where it stopped, ``episodes=10`` after ``episodes=5`` runs seeds 5-9, and
    ``episodes=2`` after ``episodes=5`` runs nothing and counts the first two seeds only. However
    the run ends (finished, Ctrl-C, an error), ``results.json`` is written from the episodes
    finished, then the exception, if any, propagates.

    Args:
        config: what to run.
        out: the output directory.
        on_episode: called with (row, seed, record) after each episode is logged.
        workers: episodes run at once in local worker processes (1: in this process).
        ray: Ray to run them on: a cluster address, ``auto`` (one already running), ``local`` (a
            private one here), or ``$RAY_ADDRESS``.

    Raises:
        ConfigError: ``out`` holds a bench run with other settings, or another bench is running
            into it (`skillpoint.bench.trials.output_lock`).
    """
    out = Path(out)
    if config.link.remote and (workers > 1 or ray):
        raise ConfigError(
            "--robot runs one episode at a time on the one served robot: leave out --workers and --ray"
        )
    with output_lock(out, "bench execute"):  # one bench per --out, from opening the log to results
        return _run_execute(config, out, on_episode, workers, ray)


def _run_execute(
    config: ExecuteConfig,
    out: Path,
    on_episode: Callable[[str, int, dict[str, Any]], None] | None,
    workers: int,
    ray: str | None,
) -> list[Row]:
    episode_log = _open_output(out, config)
    seeds = range(config.first_seed, config.first_seed + config.episodes)
    specs = config.row_specs()
    labels = [r.label for r in specs]
    parts = [C.PARTS[g].label for g in get_task(config.task).gears]
    jobs = [
        Job(
            "skillpoint.bench.execute:run_episode_job",
            {"config": config, "row": label, "seed": seed},
            (label, seed),
        )
        for seed in seeds
        for label in labels
        if (label, seed) not in episode_log
    ]
    try:
        for job, result in run_jobs(jobs, workers=workers, ray=ray):
            label, seed = job.key
            if "success" not in result:  # the job itself failed (a worker that died twice)
                result = {"success": False, "parts": dict.fromkeys(parts, False), **result}
            rec = {"row": label, "seed": seed, **result}
            episode_log.append(rec)
            if on_episode is not None:
                on_episode(label, seed, rec)
    finally:
        for runner in _RUNNERS.values():
            runner.close()
        _RUNNERS.clear()
        # Only the requested seeds count, once each, in seed order (not the order they ran in).
        robot = {"robot": config.link.robot} if config.link.remote else {}
        rows = {
            r.label: Row(r.label, meta={**r.meta(config.skills), "disturb": config.disturb, **robot})
            for r in specs
        }
        for seed in seeds:
            for label in labels:
                if (label, seed) in episode_log:
                    rows[label].episodes.append(episode_log.records[(label, seed)])
        summary = {
            "config": config.to_json(),
            "episodes": config.episodes,
            "split": config.split,  # the seeds' purpose (`skillpoint.seeds`): dev, or the sealed test
            "complete": all(r.n == config.episodes for r in rows.values()),
            "rows": [r.summary() for r in rows.values()],
        }
        write_json(out / RESULTS_FILE, summary)
    return list(rows.values())


def format_table(rows: list[Row]) -> list[list[str]]:
    """Table cells: row, full-task success, then per-part success."""
    parts = sorted({p for r in rows for p in r.parts()})
    table = [["system", "full task", *parts]]
    for r in rows:
        cells = [format_rate(*r.parts().get(p, (0, 0)), interval=True) for p in parts]
        table.append([r.label, format_rate(r.k, r.n, interval=True), *cells])
    return table


def render_table(rows: list[Row], title: str) -> Any:
    """The table as a rich table, every cell plain text.

    Cells are `rich.text.Text`, never markup: a row's label ends in its condition in brackets
    (``[oracle pointer, gauss 8 px, segment locate]``), which rich would read as a style tag and drop.
    """
    from rich.table import Table
    from rich.text import Text

    cells = format_table(rows)
    table = Table(title=Text(title))
    for head in cells[0]:
        table.add_column(Text(head))
    for row in cells[1:]:
        table.add_row(*(Text(c) for c in row))
    return table


def render_judges(rows: list[Row]) -> Any | None:
    """The observed judge's confusion table against the simulator's, per row and skill (None: no data).

    One line per row and skill: outcomes compared, agreement, false successes (the observed judge
    says the skill worked, the simulator says not: what would make the loop move on wrongly), false
    failures, held-part disagreements; and per row the episodes that ended ``done`` unassembled.
    """
    from rich.table import Table
    from rich.text import Text

    table = Table(title=Text("observed judge vs simulator, per skill (the simulator scores)"))
    for head in (
        "row",
        "skill",
        "outcomes",
        "agree",
        "false success",
        "false failure",
        "holding differs",
        "done unassembled",
    ):
        table.add_column(Text(head))
    lines = 0
    for r in rows:
        agreement = r.judge_agreement()["skills"]
        unassembled = sum(bool(e.get("done_unassembled")) for e in r.episodes)
        for skill, c in sorted(agreement.items()):
            n = c["n"]
            table.add_row(
                *(
                    Text(x)
                    for x in (
                        r.label,
                        skill,
                        str(n),
                        format_rate(c["agree"], n),
                        format_rate(c["false_success"], n),
                        format_rate(c["false_failure"], n),
                        str(c["holding_differs"]),
                        str(unassembled),
                    )
                )
            )
            lines += 1
    return table if lines else None
