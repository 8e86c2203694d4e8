import numpy as np
import pytest

from skillpoint.agent import AgentConfig, AssemblyAgent, sim_stages
from skillpoint.decide import StageOptions
from skillpoint.errors import BackendUnavailableError, DecisionError
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.skills import load_skills
from skillpoint.skills.base import SkillResult
from skillpoint.types import Decision


@pytest.fixture
def env():
    e = GearAssemblyEnv(EnvConfig(task="gear-1", scene_size=(160, 160), render_policy_cameras=False))
    e.reset(seed=3)
    yield e
    e.close()


class ScriptedReasoner:
    """Answers from a list of (skill, object label, target label); records every context it saw."""

    def __init__(self, answers):
        self.answers = list(answers)
        self.contexts = []

    def decide(self, scene, context):
        self.contexts.append(context)
        answer = self.answers.pop(0) if self.answers else ("done", None, None)
        if isinstance(answer, Exception):
            raise answer
        skill, obj, tgt = answer
        current = scene.in_image("current")
        oid = next(m.id for m in current if m.label == obj) if obj else None
        tid = next(m.id for m in current if m.label == tgt) if tgt else None
        return Decision(skill, oid, tid, rationale="scripted test answer")


class FailingSkill:
    name, kind = "pick", "scripted"

    def __init__(self):
        self.calls = 0

    def run(self, env, on_step=None):
        self.calls += 1
        return SkillResult(False, 0, note="the gripper closed on nothing: no part is held")


def test_oracle_stages_and_scripted_skills_assemble_and_end_on_done(env):
    pointer, reasoner, locate = sim_stages(env, StageOptions(reasoner="oracle"))
    result = AssemblyAgent(env, pointer, reasoner, load_skills("scripted"), locate=locate).run()
    assert result.success and result.ended_by == "done"
    assert [s.decision.skill for s in result.steps] == ["pick", "insert", "done"]
    assert [s.outcome for s in result.steps] == ["success", "success", "skipped"]
    assert result.part_status == {"medium gear": True}
    assert result.steps[0].target_world is not None and result.steps[0].timings_s["skill"] > 0


def test_rule_reasoner_with_depth_locate_assembles(env):
    pointer, reasoner, _ = sim_stages(env)
    # Locate through the depth image instead of the oracle's true positions.
    result = AssemblyAgent(env, pointer, reasoner, load_skills("scripted")).run()
    assert result.success, [(s.decision and s.decision.skill, s.outcome, s.error) for s in result.steps]


def test_budget_is_respected_and_every_step_recorded(env):
    pointer, _, locate = sim_stages(env)
    reasoner = ScriptedReasoner([("init", None, None)] * 10)
    result = AssemblyAgent(env, pointer, reasoner, {}, AgentConfig(max_iterations=3), locate=locate).run()
    assert result.ended_by == "budget" and len(result.steps) == 3
    assert [s.iteration for s in result.steps] == [0, 1, 2]
    assert not result.success


def test_a_failed_skill_reaches_the_history(env):
    pointer, _, locate = sim_stages(env)
    reasoner = ScriptedReasoner([("pick", "medium gear", None), ("done", None, None)])
    skill = FailingSkill()
    result = AssemblyAgent(env, pointer, reasoner, {"pick": skill}, locate=locate).run()
    assert skill.calls == 1
    assert result.steps[0].outcome == "failed"
    seen = reasoner.contexts[1].history
    assert len(seen) == 1 and seen[0].outcome == "failed" and "nothing" in seen[0].note
    assert seen[0].object_label == "medium gear"


def test_out_of_workspace_target_is_refused_and_not_driven_to(env):
    pointer, _, _ = sim_stages(env)
    reasoner = ScriptedReasoner([("pick", "medium gear", None), ("done", None, None)])
    skill = FailingSkill()
    agent = AssemblyAgent(
        env, pointer, reasoner, {"pick": skill}, locate=lambda marker, images: np.array([0.9, 0.0, 0.02])
    )
    result = agent.run()
    assert result.steps[0].outcome == "refused"
    assert "outside the workspace" in result.steps[0].error
    assert skill.calls == 0  # nothing ran
    assert reasoner.contexts[1].history[0].outcome == "refused"


def test_invalid_decisions_are_recorded_and_the_loop_goes_on(env):
    pointer, _, locate = sim_stages(env)
    reasoner = ScriptedReasoner([DecisionError("skill 'grab' is not a primitive", attempts=("{bad}",))])
    result = AssemblyAgent(env, pointer, reasoner, {}, locate=locate).run()
    assert [s.outcome for s in result.steps] == ["invalid", "skipped"]
    assert reasoner.contexts[1].history[0].outcome == "invalid"


def test_unreachable_server_ends_the_episode_with_an_error(env):
    pointer, _, locate = sim_stages(env)
    reasoner = ScriptedReasoner([BackendUnavailableError("cannot reach http://localhost:9/v1")])
    result = AssemblyAgent(env, pointer, reasoner, {}, locate=locate).run()
    assert result.ended_by == "error" and len(result.steps) == 1
    assert "cannot reach" in result.steps[0].error
