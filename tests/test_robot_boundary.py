"""The loop on a `Robot` that is not the simulator: only the protocol, and its own observations.

`tests/mocks/cell_robot.py` is a ray-cast toy cell (no MuJoCo, no SimTruth). The loop must assemble
it with the observed judge deciding every outcome from the gripper opening and the depth images,
touching nothing the `Robot` protocol does not name.
"""

import numpy as np
import pytest

from mocks.cell_robot import DescendSkill, Gear, ProtocolOnly, ToyCell, ToyRobot
from skillpoint.agent import AgentConfig, AssemblyAgent
from skillpoint.perception.oracle import OraclePointer
from skillpoint.reasoning.rule import RuleReasoner
from skillpoint.robot import Robot
from skillpoint.sim import oracle as sim_oracle


@pytest.fixture
def no_simulator(monkeypatch):
    """Any use of the simulator's privileged view fails the test."""

    def refuse(*args, **kwargs):
        raise AssertionError("SimTruth was built: the loop read the simulator")

    monkeypatch.setattr(sim_oracle.SimTruth, "__init__", refuse)


def toy(gears: dict[str, tuple[float, float]], goal: dict[str, str]) -> ToyCell:
    return ToyCell({k: Gear(k, xy) for k, xy in gears.items()}, goal)


def test_the_toy_robot_is_a_robot_and_its_guard_refuses_what_the_protocol_does_not_name():
    robot = ProtocolOnly(ToyRobot(toy({"medium gear": (-0.1, -0.1)}, {"medium gear": "middle shaft"})))
    assert isinstance(ToyRobot(toy({}, {})), Robot)
    robot.tcp_pose()
    assert robot.touched == {"tcp_pose"}
    with pytest.raises(AttributeError, match="does not name"):
        robot.world  # noqa: B018 - the back door a loop must not use
    assert getattr(robot, "gear_states", None) is None  # a probe that swallows the refusal ...
    assert robot.refused == ["world", "gear_states"]  # ... is recorded all the same


def test_pick_insert_done_on_a_robot_that_is_not_the_simulator(no_simulator):
    world = toy({"medium gear": (-0.12, -0.10)}, {"medium gear": "middle shaft"})
    robot = ProtocolOnly(ToyRobot(world))
    skills = {"pick": DescendSkill("pick"), "insert": DescendSkill("insert")}
    agent = AssemblyAgent(robot, OraclePointer(world.ground_truth_points), RuleReasoner(), skills)
    result = agent.run()
    done = [(s.decision.skill, s.outcome, s.error) for s in result.steps]
    assert done == [("pick", "success", None), ("insert", "success", None), ("done", "skipped", None)]
    assert result.steps[0].judges["observed"]["note"] == "holding the medium gear"
    assert result.steps[1].judges["observed"]["note"] == "the medium gear is seated on the middle shaft"
    assert result.success and result.scored_by == "observed" and result.judged == {"observed": True}
    assert world.seated() == {"medium gear": True}  # and it really is
    assert robot.refused == []  # nothing outside the protocol was asked for
    assert {"cell", "scene_images", "gripper_opening", "step"} <= robot.touched


def test_the_observed_judge_catches_a_pick_that_closes_on_nothing_and_a_wrong_grasp(no_simulator):
    """Move goes beside the gear (the fingers close on nothing), then onto the other gear: each is a
    failed pick, the second naming the gear held; the loop goes on from holding it."""
    world = toy(
        {"small gear": (-0.15, -0.12), "large gear": (0.05, -0.10)},
        {"small gear": "left shaft", "large gear": "right shaft"},
    )
    robot = ProtocolOnly(ToyRobot(world))
    targets = [np.array([-0.05, -0.05, 0.024]), np.array([0.05, -0.10, 0.024])]

    def locate(marker, scene):
        return targets.pop(0) if targets else np.array([0.08, 0.10, 0.032])

    class Answers:
        def __init__(self):
            self.contexts = []

        def decide(self, scene, context):
            from skillpoint.types import Decision

            self.contexts.append(context)
            current = {m.label: m.id for m in scene.in_image("current")}
            if len(self.contexts) <= 2:
                return Decision("pick", current["small gear"], None)
            return Decision("done", None, None)

    reasoner = Answers()
    skills = {"pick": DescendSkill("pick"), "insert": DescendSkill("insert")}
    result = AssemblyAgent(
        robot,
        OraclePointer(world.ground_truth_points),
        reasoner,
        skills,
        AgentConfig(max_iterations=3),
        locate=locate,
    ).run()
    first, second = result.steps[0], result.steps[1]
    assert first.outcome == "failed" and first.error == "the gripper closed on nothing: no part is held"
    assert second.outcome == "failed"
    assert second.error == "grasped the large gear instead of the small gear: the large gear is held"
    assert reasoner.contexts[2].holding == "large gear"  # a state to continue from
    assert robot.refused == []
    assert (
        result.steps[2].outcome == "invalid" and "gripper still holds the large gear" in result.steps[2].error
    )


def test_a_robot_that_fails_at_init_ends_the_episode_with_the_reason_not_a_traceback(no_simulator):
    from skillpoint.errors import RobotError

    class Dying(ToyRobot):
        def step(self, action):
            raise RobotError("robot tcp://127.0.0.1:9: the server closed the connection during 'step'")

    world = toy({"medium gear": (-0.12, -0.10)}, {"medium gear": "middle shaft"})
    result = AssemblyAgent(Dying(world), OraclePointer(world.ground_truth_points), RuleReasoner(), {}).run()
    assert result.ended_by == "error" and not result.success
    assert "server closed the connection during 'step' (at init)" in result.steps[0].error
