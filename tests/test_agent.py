import numpy as np
import pytest

from mocks.loop import FailingSkill, ScriptedReasoner
from skillpoint.agent import AgentConfig, AssemblyAgent
from skillpoint.errors import BackendUnavailableError, DecisionError
from skillpoint.sensor import CameraSetup
from skillpoint.sim import constants as C
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.oracle import SimTruth
from skillpoint.skills import load_skills
from skillpoint.skills.base import SkillOutcome
from skillpoint.skills.observed import ObservedJudge
from skillpoint.stages import StageOptions, build_stages
from skillpoint.types import DecisionContext


def sim_stages(env, options=None):
    stages = build_stages(options, SimTruth(env))
    return stages.pointer, stages.reasoner, stages.locate


@pytest.fixture
def env(gear1_env):
    return gear1_env


class FakeClock:
    """The stage timer's ``time.perf_counter``: it stands still except when a skill advances it."""

    def __init__(self):
        self.now = 100.0

    def perf_counter(self):
        return self.now


def test_oracle_stages_and_scripted_skills_assemble_and_end_on_done(env, monkeypatch):
    clock = FakeClock()
    # the agent's stage timings (`decision_point.timing_into`) read this clock
    monkeypatch.setattr("skillpoint.decision_point.time", clock)
    skills = load_skills("scripted")
    for name, seconds in (("pick", 2.5), ("insert", 0.75)):  # each skill's run "takes" this long

        def run(robot, on_step=None, _run=skills[name].run, _seconds=seconds):
            clock.now += _seconds
            return _run(robot, on_step=on_step)

        monkeypatch.setattr(skills[name], "run", run)
    pointer, reasoner, locate = sim_stages(env, StageOptions(reasoner="oracle"))
    result = AssemblyAgent(env, pointer, reasoner, skills, locate=locate).run()
    assert result.success and result.ended_by == "done"
    assert [s.decision.skill for s in result.steps] == ["pick", "insert", "done"]
    assert [s.outcome for s in result.steps] == ["success", "success", "skipped"]
    assert result.part_status == {"medium gear": True}
    assert result.steps[0].target_world is not None
    # each stage is the time of its own block: the skill stage the skill's run alone, 2.5 s for the
    # pick and 0.75 s for the insert (the fake clock moves only there), every other stage 0 s
    looked = {"observe": 0.0, "pointing": 0.0, "identity": 0.0, "marking": 0.0, "reasoning": 0.0}
    acted = {"locate": 0.0, "move": 0.0, "judge": 0.0}
    assert [s.timings_s for s in result.steps] == [
        {**looked, **acted, "skill": 2.5},
        {**looked, **acted, "skill": 0.75},
        looked,  # done runs no skill
    ]


def test_rule_reasoner_with_depth_locate_assembles(env):
    # Locate through the depth image instead of the oracle's true positions.
    pointer, reasoner, locate = sim_stages(env, StageOptions(locate="depth"))
    result = AssemblyAgent(env, pointer, reasoner, load_skills("scripted"), locate=locate).run()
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
        env, pointer, reasoner, {"pick": skill}, locate=lambda marker, scene: np.array([0.9, 0.0, 0.02])
    )
    result = agent.run()
    assert result.steps[0].outcome == "refused"
    assert "outside the workspace" in result.steps[0].error
    assert skill.calls == 0  # nothing ran
    assert reasoner.contexts[1].history[0].outcome == "refused"


def test_invalid_decisions_are_recorded_and_the_loop_goes_on(env):
    pointer, _, locate = sim_stages(env)
    reasoner = ScriptedReasoner([DecisionError("skill 'grab' is not a primitive", attempts=("{bad}",))])
    # the scripted reasoner's closing done is taken as it is (confirming it is tested below)
    config = AgentConfig(confirm_done=False)
    result = AssemblyAgent(env, pointer, reasoner, {}, config, locate=locate).run()
    assert [s.outcome for s in result.steps] == ["invalid", "skipped"]
    assert reasoner.contexts[1].history[0].outcome == "invalid"


def test_unreachable_server_ends_the_episode_with_an_error(env):
    pointer, _, locate = sim_stages(env)
    reasoner = ScriptedReasoner([BackendUnavailableError("cannot reach http://localhost:9/v1")])
    result = AssemblyAgent(env, pointer, reasoner, {}, locate=locate).run()
    assert result.ended_by == "error" and len(result.steps) == 1
    assert "cannot reach" in result.steps[0].error


def test_the_same_invalid_decision_twice_goes_back_to_init_and_a_third_time_ends_stuck(env):
    """Identical invalid answers do not burn the budget: init after two, stuck after three."""
    pointer, _, locate = sim_stages(env)
    stuck = DecisionError("the gripper holds the medium gear; pick needs an empty gripper")
    reasoner = ScriptedReasoner([stuck] * 10)
    result = AssemblyAgent(env, pointer, reasoner, {}, AgentConfig(max_iterations=12), locate=locate).run()
    assert result.ended_by == "stuck"
    assert [s.outcome for s in result.steps] == ["invalid"] * 3
    assert "back to init" in result.steps[1].error and "stuck" in result.steps[2].error
    assert len(reasoner.contexts) == 3  # the budget of 12 was not spent


def test_a_different_invalid_decision_resets_the_count(env):
    pointer, _, locate = sim_stages(env)
    a, b = DecisionError("answer A is wrong"), DecisionError("answer B is wrong")
    reasoner = ScriptedReasoner([a, b, a, b, ("done", None, None)])
    config = AgentConfig(confirm_done=False)
    result = AssemblyAgent(env, pointer, reasoner, {}, config, locate=locate).run()
    assert [s.outcome for s in result.steps] == ["invalid"] * 4 + ["skipped"]
    assert result.ended_by == "done"


def test_the_ground_truth_reasoner_answers_from_the_agents_holding(env):
    """One truth for holding: the oracle's answer follows the context's holding (what the agent
    knows, from the judge), never a second reading of the simulator that could disagree with it."""
    truth = SimTruth(env)
    assert truth.held_part() is None
    holding = DecisionContext("", ("medium gear",), ("middle shaft",), holding="medium gear")
    empty = DecisionContext("", ("medium gear",), ("middle shaft",), holding=None)
    assert truth.answer(holding) == ("insert", "medium gear", "middle shaft")
    assert truth.answer(empty) == ("pick", "medium gear", None)


def test_a_wrong_gear_grasp_is_a_failed_pick_that_names_the_gear_held():
    env = GearAssemblyEnv(EnvConfig(task="gear-2", scene_size=(160, 160), render_policy_cameras=False))
    try:
        env.reset(seed=5)
        pointer, _, _ = sim_stages(env)
        truth = SimTruth(env)
        small = truth.true_point("small gear")
        # Ask to pick the large gear, but Move goes to the small one (a pointer confusion).
        reasoner = ScriptedReasoner([("pick", "large gear", None), ("done", None, None)])
        agent = AssemblyAgent(
            env, pointer, reasoner, load_skills("scripted"), locate=lambda marker, scene: small
        )
        result = agent.run()
        first = result.steps[0]
        assert first.outcome == "failed"
        assert first.error == "grasped the small gear instead of the large gear: the small gear is held"
        assert reasoner.contexts[1].holding == "small gear"
        assert reasoner.contexts[1].history[0].note == first.error
    finally:
        env.close()


def test_the_loop_notices_a_knocked_off_gear_from_the_images_and_redoes_it():
    """After the medium gear is seated, a disturbance knocks it onto the table; nothing tells the
    reasoner, yet the rule baseline (with 8 px pointing error) sees it and inserts it again."""
    from skillpoint.sim.disturb import disturb

    env = GearAssemblyEnv(EnvConfig(task="gear-1", scene_size=(512, 512), render_policy_cameras=False))
    try:
        env.reset(seed=3)
        stages = build_stages(StageOptions(point_noise="8"), SimTruth(env), seed=3)
        rng = np.random.default_rng(0)
        notes = []

        def events(iteration):
            if iteration == 2 and not notes:  # after pick + insert
                notes.append(disturb(env, rng))
                return notes[-1]
            return None

        agent = AssemblyAgent(
            env, stages.pointer, stages.reasoner, load_skills("scripted"), locate=stages.locate, events=events
        )
        result = agent.run()
    finally:
        env.close()
    assert notes == [notes[0]] and notes[0].startswith("the medium gear was knocked off the middle shaft")
    assert [(s.decision.skill, s.outcome) for s in result.steps] == [
        ("pick", "success"),
        ("insert", "success"),
        ("pick", "success"),
        ("insert", "success"),
        ("done", "skipped"),
    ]
    assert "knocked off" in result.steps[2].decision.rationale
    assert result.success


@pytest.mark.slow
def test_a_misplaced_gear_on_a_swapped_pair_is_put_down_on_a_table_spot_and_the_task_finishes():
    env = GearAssemblyEnv(
        EnvConfig(task="gear-3-misplaced", scene_size=(256, 256), render_policy_cameras=False)
    )
    try:
        env.reset(seed=2)  # a swapped pair (small and large on each other's shafts)
        assert len(env.layout.initial_shafts) == 2
        stages = build_stages(StageOptions(), SimTruth(env), seed=2)
        result = AssemblyAgent(
            env, stages.pointer, stages.reasoner, load_skills("scripted"), locate=stages.locate
        ).run()
    finally:
        env.close()
    skills = [s.decision.skill for s in result.steps]
    assert skills[:2] == ["pick", "place"] and result.steps[1].target_label.startswith("table spot")
    assert result.success and skills[-1] == "done" and "place" not in skills[2:]


@pytest.mark.slow
def test_the_loop_puts_the_spacer_ring_on_before_its_gear_and_finishes_the_stack():
    """gear-3-stacked through Stage 1 (oracle points, segment locate), the rule reasoner and the
    scripted skills: the spacer is inserted before its gear, the gear then seats on top of it."""
    env = GearAssemblyEnv(
        EnvConfig(task="gear-3-stacked", scene_size=(256, 256), render_policy_cameras=False)
    )
    try:
        env.reset(seed=100003)
        upper = C.PARTS[env.layout.under["spacer"]].label
        stages = build_stages(StageOptions(), SimTruth(env), seed=100003)
        result = AssemblyAgent(
            env, stages.pointer, stages.reasoner, load_skills("scripted"), locate=stages.locate
        ).run()
    finally:
        env.close()
    done = [(s.decision.skill, s.object_label, s.outcome) for s in result.steps]
    assert result.success and done[-1][0] == "done", done
    inserts = [label for skill, label, outcome in done if skill == "insert" and outcome == "success"]
    assert inserts.index("spacer ring") < inserts.index(upper)
    assert result.part_status == {
        "small gear": True,
        "medium gear": True,
        "large gear": True,
        "spacer ring": True,
    }


def test_a_done_the_observations_do_not_agree_with_is_refused_and_says_what_is_not_assembled(env):
    """The reasoner says done on the untouched cell: the observed judge sees the medium gear on the
    table, not on its goal shaft; done is refused twice (then init), and a third time the loop is stuck."""
    pointer, _, locate = sim_stages(env)
    reasoner = ScriptedReasoner([("done", None, None)] * 5)
    result = AssemblyAgent(env, pointer, reasoner, {}, locate=locate).run()
    assert [s.outcome for s in result.steps] == ["invalid"] * 3 and result.ended_by == "stuck"
    first = result.steps[0].error
    assert first.startswith("done refused: the observations disagree")
    assert "the medium gear on the table (flat) (goal: the middle shaft)" in first
    assert not result.success and result.judged == {"observed": False}


class UnsureThenSure:
    """A decision judge whose first reading of every skill cannot tell, its second can."""

    name = "unsure"

    def __init__(self, cell):
        self.readings = []
        self._observed = ObservedJudge(cell)

    def skill_outcome(self, skill, intended, held_before, target, evidence):
        self.readings.append(evidence.after)
        if len(self.readings) % 2:
            return SkillOutcome(False, "the medium gear is not seen on the cell", None, certain=False)
        return SkillOutcome(False, "the gripper closed on nothing: no part is held", None)

    def task_status(self, images, markers=None):
        return self._observed.task_status(images, markers)


@pytest.mark.parametrize("camera", ["ideal", "d435"])
def test_a_reading_that_cannot_tell_is_read_again_from_a_new_capture_on_a_noisy_camera(camera):
    setup = CameraSetup.parse(camera)
    env = GearAssemblyEnv(
        EnvConfig(task="gear-1", scene_size=(160, 160), render_policy_cameras=False, camera=setup)
    )
    try:
        env.reset(seed=3)
        pointer, _, locate = sim_stages(env)
        judge = UnsureThenSure(env.cell())
        reasoner = ScriptedReasoner([("pick", "medium gear", None)])
        config = AgentConfig(max_iterations=2, confirm_done=False)
        result = AssemblyAgent(
            env, pointer, reasoner, {"pick": FailingSkill()}, config, locate, judge=judge
        ).run()
        first = result.steps[0]
        if setup.noise.exact:  # the same image again would say the same: the reading stands
            assert len(judge.readings) == 1
            assert first.judges["unsure"]["certain"] is False
            assert first.error == "the medium gear is not seen on the cell"
        else:  # one more capture (its own noise), and the loop acts on the reading that can tell
            assert len(judge.readings) == 2
            assert judge.readings[0].depth is not judge.readings[1].depth
            assert not np.array_equal(judge.readings[0].depth, judge.readings[1].depth)
            assert first.judges["unsure"]["certain"] is True
            assert first.error == "the gripper closed on nothing: no part is held"
    finally:
        env.close()


@pytest.mark.parametrize("disturbed", [False, True], ids=["undisturbed", "disturbed"])
def test_the_next_iteration_observes_the_judges_capture_unless_the_world_changed_since(
    env, monkeypatch, disturbed
):
    """After a skill the judge parks and captures; nothing moves before the next iteration, so it
    observes that capture instead of taking the same one again. A disturbance between iterations
    changes the world: then it captures anew."""
    captures = []
    real = env.scene_images

    def counted():
        images = real()
        captures.append(images)
        return images

    monkeypatch.setattr(env, "scene_images", counted)
    pointer, reasoner, locate = sim_stages(env)
    events = (lambda it: "a gear was nudged" if it else None) if disturbed else None
    traces = []

    class Keep:
        def on_iteration(self, trace):
            traces.append(trace)

        def on_frame(self, robot):
            pass

        def on_end(self, result):
            pass

    agent = AssemblyAgent(
        env, pointer, reasoner, load_skills("scripted"), AgentConfig(), locate, recorder=Keep(), events=events
    )
    result = agent.run()
    assert result.success and [s.decision.skill for s in result.steps] == ["pick", "insert", "done"]
    # observe, judge (pick), judge (insert), the final look; disturbed: + an observe per later iteration
    assert len(captures) == (6 if disturbed else 4)
    after_pick = captures[1]  # the judge's capture after the pick
    assert (traces[1].images is after_pick) is not disturbed
