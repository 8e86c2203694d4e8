"""The loop changes its approach when a skill keeps failing on a part, and looks closer to do it."""

import numpy as np
import pytest

from mocks.loop import FailingSkill, ScriptedReasoner
from skillpoint.agent import AgentConfig, AssemblyAgent
from skillpoint.perception.closer import CloserConfig, hover_pose, relocate
from skillpoint.retry import APPROACHES, approach_for
from skillpoint.sim import constants as C
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.oracle import SimTruth
from skillpoint.skills.move import move
from skillpoint.stages import build_stages


@pytest.fixture
def env(gear1_env):
    return gear1_env


class Traces:
    """A recorder that keeps every iteration's trace."""

    def __init__(self):
        self.traces = []

    def on_iteration(self, trace):
        self.traces.append(trace)

    def on_frame(self, robot):
        pass

    def on_end(self, result):
        pass


def test_no_two_attempts_in_a_row_are_the_same_and_a_spent_list_ends():
    for skill, options in APPROACHES.items():
        assert len(options) <= 4  # no part gets more than a handful of attempts in a row
        assert len(set(options)) == len(options), skill
        assert approach_for(skill, 0).describe() == ""  # the first attempt is the plain one
        assert approach_for(skill, len(options)) is None
    # holding a part, nothing opens the gripper (init would drop it)
    assert not any(a.init_first for s in ("insert", "place") for a in APPROACHES[s])
    assert approach_for("init", 7) is not None  # init has no list: always attempted


def test_a_pick_that_keeps_failing_is_attempted_differently_each_time_then_refused(env):
    stages = build_stages(None, SimTruth(env))
    reasoner = ScriptedReasoner([("pick", "medium gear", None)] * 6)
    skill, traces = FailingSkill(), Traces()
    agent = AssemblyAgent(
        env, stages.pointer, reasoner, {"pick": skill}, AgentConfig(max_iterations=6), stages.locate, traces
    )
    result = agent.run()
    approaches = [t.approach for t in traces.traces[:4]]
    assert approaches[0] == ""
    assert "looked closer" in approaches[1] and "attempt 2" in approaches[1]
    assert "back to init" in approaches[2] and "turned +90 deg" in approaches[3]
    assert skill.calls == 4  # the fifth attempt is refused, not run
    assert result.steps[4].outcome == "invalid" and "failed 4 times in a row" in result.steps[4].error
    # the closer look found the gear where it is (the wrist camera's depth, not the simulator)
    truth = env.gear_states()["medium"].pos
    look = traces.traces[1].closer
    assert look is not None and look.point is not None
    assert np.linalg.norm(look.point[:2] - truth[:2]) < 0.002


def test_without_varied_retries_every_attempt_is_the_same(env):
    stages = build_stages(None, SimTruth(env))
    reasoner = ScriptedReasoner([("pick", "medium gear", None)] * 5)
    skill, traces = FailingSkill(), Traces()
    config = AgentConfig(max_iterations=5, vary_retries=False)
    AssemblyAgent(env, stages.pointer, reasoner, {"pick": skill}, config, stages.locate, traces).run()
    assert skill.calls == 5
    assert all(t.approach == "" and t.closer is None for t in traces.traces)


def test_the_wrist_camera_relocates_a_part_the_scene_camera_placed_off(env):
    truth = env.gear_states()["medium"]
    top = truth.pos + np.array([0, 0, C.PARTS["medium"].height])
    off = top + np.array([0.012, -0.008, 0.0])  # a locate 14 mm off
    move(env, hover_pose(off, env.tcp_pose()[3]), grip=1.0)
    cfg = CloserConfig()
    look = relocate(env.camera_view(cfg.camera, (cfg.size, cfg.size)), off, env.cell(), cfg)
    assert look.point is not None, look.note
    assert np.linalg.norm(look.point[:2] - top[:2]) < 0.0015
    assert abs(look.point[2] - top[2]) < 0.002
    assert 13 < look.shift_mm < 16 and "re-located" in look.note


def test_a_closer_look_that_sees_no_part_near_the_point_keeps_it(env):
    empty = np.array([-0.15, -0.15, 0.0])  # bare table
    move(env, hover_pose(empty, env.tcp_pose()[3]), grip=1.0)
    cfg = CloserConfig()
    look = relocate(env.camera_view(cfg.camera, (cfg.size, cfg.size)), empty, env.cell(), cfg)
    assert look.point is None and look.shift_mm == 0.0 and "kept" in look.note


def test_with_a_real_scene_camera_the_wrist_camera_is_a_noisy_close_range_one_and_still_finds_the_part():
    from skillpoint.sensor import CameraSetup

    noisy = GearAssemblyEnv(
        EnvConfig(
            task="gear-1", scene_size=(96, 96), render_policy_cameras=False, camera=CameraSetup.parse("d435")
        )
    )
    try:
        noisy.reset(seed=3)
        top = noisy.gear_states()["medium"].pos + np.array([0, 0, C.PARTS["medium"].height])
        off = top + np.array([-0.01, 0.01, 0.0])
        move(noisy, hover_pose(off, noisy.tcp_pose()[3]), grip=1.0)
        cfg = CloserConfig()
        view = noisy.camera_view(cfg.camera, (cfg.size, cfg.size))
        exact = noisy.render_camera(cfg.camera, (cfg.size, cfg.size), depth=True)
        assert not np.array_equal(view.depth, exact)  # the D405's noise, quantisation and holes
        look = relocate(view, off, noisy.cell(), cfg)
        assert look.point is not None, look.note
        assert np.linalg.norm(look.point[:2] - top[:2]) < 0.003
    finally:
        noisy.close()
