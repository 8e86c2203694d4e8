"""Experiment 2: does the loop with learned primitives assemble where one monolithic policy does not?

Rows, all on the same held-out seeds: (a) the proposed system, a reasoner choosing primitives that
learned skills execute; (b) the monolithic baseline, one policy of the same architecture trained on
whole-task demonstrations with the same budget; (c) the same reasoner with scripted skills (the upper
bound of execution). Each episode's outcome is appended to ``episodes.jsonl`` as soon as it ends
(`skillpoint.bench.trials.TrialLog`, keyed by (row, seed)), so an interrupted bench continues where it
stopped; ``results.json`` holds the summary table of the requested seeds.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch

from skillpoint.agent import AgentConfig, AssemblyAgent
from skillpoint.bench.monolithic import MONOLITHIC_MAX_STEPS, MonolithicPolicy
from skillpoint.bench.trials import TrialLog, write_json
from skillpoint.errors import ConfigError
from skillpoint.policy.view import checkpoint_image_size
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.oracle import SimTruth
from skillpoint.skills import load_skills, skills_image_size
from skillpoint.skills.evaluate import HELD_OUT_SEED
from skillpoint.stages import StageOptions, build_stages
from skillpoint.stats import format_rate, wilson_interval


@dataclass(frozen=True)
class ExecuteConfig:
    """What experiment 2 runs.

    Attributes:
        task: simulated task variant.
        episodes: held-out episodes per row.
        first_seed: seed of the first episode (the same seeds for every row).
        stages: the proposed system's Stage 1 / Stage 2.
        skills: ``learned:DIR`` for row (a), or None to leave it out.
        monolithic: checkpoint of the whole-task policy for row (b), or None.
        scripted: include row (c).
        agent: the loop's settings (iteration budget, ...).
        monolithic_max_steps: control-step budget of the monolithic policy.
        scene_size: scene camera size for the VLM images.
    """

    task: str = "gear-3"
    episodes: int = 50
    first_seed: int = HELD_OUT_SEED
    stages: StageOptions = field(default_factory=StageOptions)
    skills: str | None = None
    monolithic: str | None = None
    scripted: bool = True
    agent: AgentConfig = field(default_factory=AgentConfig)
    monolithic_max_steps: int = MONOLITHIC_MAX_STEPS
    scene_size: int = 256

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ConfigError(f"episodes must be >= 1, got {self.episodes}")
        if self.skills is not None and not self.skills.startswith("learned:"):
            raise ConfigError(f"skills must be learned:DIR for the proposed row, got {self.skills!r}")
        if self.skills is None and self.monolithic is None and not self.scripted:
            raise ConfigError(
                "nothing to run: give --skills learned:DIR, --monolithic CKPT or keep --scripted"
            )

    def rows(self) -> list[str]:
        """Row labels, in table order."""
        reasoner = f"{self.stages.reasoner} reasoner" + (
            f" ({self.stages.model})" if self.stages.uses_model else ""
        )
        rows = []
        if self.skills:
            rows.append(f"{reasoner} + learned skills")
        if self.monolithic:
            rows.append("monolithic policy (no VLM)")
        if self.scripted:
            rows.append(f"{reasoner} + scripted skills (upper bound)")
        return rows

    def to_json(self) -> dict[str, Any]:
        """JSON form (the resume check compares it)."""
        data = asdict(self)
        data["stages"] = self.stages.settings()
        data.update(data.pop("agent"))  # the loop's settings at the top level, as the CLI names them
        data.pop("episodes")
        return data


@dataclass
class Row:
    """Outcomes of one row."""

    label: str
    episodes: list[dict[str, Any]] = field(default_factory=list)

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
            "k": self.k,
            "n": self.n,
            "rate": self.k / self.n if self.n else None,
            "wilson95": [lo, hi],
            "parts": {
                p: {"k": k, "n": n, "wilson95": list(wilson_interval(k, n))}
                for p, (k, n) in self.parts().items()
            },
        }


class _EpisodeRunner:
    """Runs one row's episode on a seed; keeps envs (one per image size), skills and policies loaded."""

    def __init__(self, config: ExecuteConfig) -> None:
        self.config = config
        self.envs: dict[int, GearAssemblyEnv] = {}
        self.skills: dict[str, dict[str, Any]] = {}
        self.monolithic: MonolithicPolicy | None = None

    def _env(self, size: int) -> GearAssemblyEnv:
        if size not in self.envs:
            self.envs[size] = GearAssemblyEnv(
                EnvConfig(
                    task=self.config.task, scene_size=(self.config.scene_size,) * 2, policy_size=(size, size)
                )
            )
        return self.envs[size]

    def close(self) -> None:
        for env in self.envs.values():
            env.close()

    def run(self, row: str, seed: int) -> dict[str, Any]:
        """One episode of ``row`` on ``seed``: success, per-part status and what it took."""
        cfg = self.config
        t = time.perf_counter()
        if row.startswith("monolithic"):
            assert cfg.monolithic is not None
            if self.monolithic is None:
                self.monolithic = MonolithicPolicy(Path(cfg.monolithic), max_steps=cfg.monolithic_max_steps)
            env = self._env(checkpoint_image_size(cfg.monolithic))
            env.reset(seed=seed)
            torch.manual_seed(seed)  # the policy's sampling noise, as in `skillpoint run`
            success, parts, steps = self.monolithic.run(env)
            return {"success": success, "parts": parts, "steps": steps, "wall_s": time.perf_counter() - t}
        spec = cfg.skills if row.endswith("learned skills") and cfg.skills else "scripted"
        if spec not in self.skills:
            self.skills[spec] = load_skills(spec)
        env = self._env(skills_image_size(spec))
        env.reset(seed=seed)
        torch.manual_seed(seed)
        stages = build_stages(cfg.stages, SimTruth(env), depth_window_px=cfg.agent.depth_window_px)
        agent = AssemblyAgent(
            env, stages.pointer, stages.reasoner, self.skills[spec], cfg.agent, locate=stages.locate
        )
        result = agent.run()
        return {
            "success": result.success,
            "parts": dict(result.part_status),
            "iterations": len(result.steps),
            "ended_by": result.ended_by,
            "failed_skills": sum(s.outcome == "failed" for s in result.steps),
            "wall_s": time.perf_counter() - t,
        }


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
    out.mkdir(parents=True, exist_ok=True)
    cfg_path = out / CONFIG_FILE
    wanted = json.loads(json.dumps(config.to_json()))
    if cfg_path.is_file():
        try:
            stored = json.loads(cfg_path.read_text(encoding="utf-8"))
        except ValueError as exc:
            raise ConfigError(f"{cfg_path} is not valid JSON ({exc}); use another --out") from None
        if stored != wanted:
            diff = ", ".join(
                f"{k}: {stored.get(k)!r} there, {wanted.get(k)!r} now"
                for k in sorted(set(stored) | set(wanted))
                if stored.get(k) != wanted.get(k)
            )
            raise ConfigError(
                f"{out} holds an execute bench with other settings ({diff}); use another --out, "
                f"or rerun with the settings in {cfg_path}"
            )
    elif (out / EPISODES_FILE).exists():
        raise ConfigError(f"{out} has {EPISODES_FILE} but no {CONFIG_FILE}; use another --out")
    else:
        write_json(cfg_path, wanted)
    return TrialLog(out / EPISODES_FILE, _episode_key)


def run_execute(
    config: ExecuteConfig,
    out: str | Path,
    on_episode: Callable[[str, int, dict[str, Any]], None] | None = None,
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

    Raises:
        ConfigError: ``out`` holds a bench run with other settings.
    """
    out = Path(out)
    episode_log = _open_output(out, config)
    seeds = range(config.first_seed, config.first_seed + config.episodes)
    labels = config.rows()
    runner = _EpisodeRunner(config)
    try:
        for seed in seeds:
            for label in labels:
                if (label, seed) in episode_log:
                    continue
                rec = {"row": label, "seed": seed, **runner.run(label, seed)}
                episode_log.append(rec)
                if on_episode is not None:
                    on_episode(label, seed, rec)
    finally:
        runner.close()
        # Only the requested seeds count, once each, in seed order (not the order they ran in).
        rows = {label: Row(label) for label in labels}
        for seed in seeds:
            for label in labels:
                if (label, seed) in episode_log:
                    rows[label].episodes.append(episode_log.records[(label, seed)])
        summary = {
            "config": config.to_json(),
            "episodes": config.episodes,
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
