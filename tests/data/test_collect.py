import numpy as np
import pytest

from skillpoint.data.collect import CollectConfig, collect
from skillpoint.data.store import DemoStore
from skillpoint.errors import ConfigError, DatasetError
from skillpoint.skills.spec import SKILL_SPECS, get_skill_spec


def test_collect_records_fixed_length_primitive_episodes_and_resumes(tmp_path):
    out = tmp_path / "pick.zarr"
    store = collect(out, CollectConfig(skill="pick", episodes=1, image_size=24))
    assert store.n_episodes == 1
    assert store.episode_lengths.tolist() == [SKILL_SPECS["pick"].steps]
    ep = store.episode(0)
    assert ep["wrist"].shape == (SKILL_SPECS["pick"].steps, 24, 24, 3)
    assert ep["action"].shape == (SKILL_SPECS["pick"].steps, 5)
    assert np.abs(ep["action"]).max() <= 1.0
    np.testing.assert_allclose(ep["ee_pose_rel"][0], 0.0, atol=1e-6)  # relative to the first pose
    assert ep["action"][:, 4].max() == 1.0  # the gripper closes during a pick

    store = collect(out, CollectConfig(skill="pick", episodes=2, image_size=24))
    again = DemoStore.open(out)
    assert again.n_episodes == 2
    assert again.episode_seeds.tolist() == [0, 1]
    assert again.attrs["config"]["skill"] == "pick"


def test_collect_refuses_to_mix_settings(tmp_path):
    out = tmp_path / "pick.zarr"
    collect(out, CollectConfig(skill="pick", episodes=1, image_size=24))
    with pytest.raises(Exception, match="different"):
        collect(out, CollectConfig(skill="pick", episodes=2, image_size=32))


def test_collect_config_validates():
    with pytest.raises(ConfigError, match="pick, place, insert, task"):
        CollectConfig(skill="grasp")  # type: ignore[arg-type]


def test_an_episode_that_raises_ends_the_collection_and_keeps_the_episodes_before_it(tmp_path, monkeypatch):
    from skillpoint.data import collect as module
    from skillpoint.errors import SkillpointError

    real, calls = module._episode, []

    def episode(env, config, rng, kind="handover"):
        calls.append(1)
        if len(calls) == 2:  # seed 1
            raise ValueError("the expert fell over")
        return real(env, config, rng, kind)

    monkeypatch.setattr(module, "_episode", episode)
    out = tmp_path / "pick.zarr"
    with pytest.raises(SkillpointError) as raised:
        collect(out, CollectConfig(skill="pick", episodes=3, image_size=24))
    assert str(raised.value) == (
        f"the episode on seed 1 failed (ValueError: the expert fell over); the 1 episode(s) before it "
        f"are in {out}, and a rerun tries seed 1 again"
    )
    assert len(calls) == 2  # nothing after the failed seed ran
    assert DemoStore.open(out).episode_seeds.tolist() == [0]


def test_the_cli_passes_workers_and_ray_and_refuses_zero_workers_before_creating_the_store(
    tmp_path, monkeypatch, capsys
):
    import skillpoint.data.collect as module
    from skillpoint.cli import main

    calls = []

    def fake_collect(out, config, on_episode=None, workers=1, ray=None, on_skip=None):
        calls.append((workers, ray))
        return DemoStore.create(out, task="t", skill="pick", cameras={"wrist": {}}, control_hz=10.0)

    monkeypatch.setattr(module, "collect", fake_collect)
    args = ["collect", "--skill", "pick", "--out", str(tmp_path / "a.zarr")]
    with pytest.raises(SystemExit) as stop:
        main([*args, "--workers", "3", "--ray", "auto"])
    assert stop.value.code == 0 and calls == [(3, "auto")]

    monkeypatch.undo()
    with pytest.raises(SystemExit) as stop:
        main(["collect", "--skill", "pick", "--out", str(tmp_path / "b.zarr"), "--workers", "0"])
    assert stop.value.code == 2
    assert capsys.readouterr().err.strip() == "error: workers must be >= 1, got 0"
    assert not (tmp_path / "b.zarr").exists()


def test_an_unstable_candidate_is_skipped_counted_and_logged_and_the_collection_goes_on(
    tmp_path, monkeypatch, caplog
):
    """Seed 1's physics blows up during its set-up: that seed is passed over as unstable (the
    collection neither stops nor records it), and the store holds seeds 0 and 2."""
    from skillpoint.sim.env import GearAssemblyEnv

    real = GearAssemblyEnv.reset

    def reset(self, *, seed=None, options=None):
        out = real(self, seed=seed, options=options)
        if seed == 1:
            self.data.qvel[self.model.joint("finger_right").dofadr[0]] = 1e9
        return out

    monkeypatch.setattr(GearAssemblyEnv, "reset", reset)
    passed_over = []
    with caplog.at_level("WARNING", logger="skillpoint.data.collect"):
        store = collect(
            tmp_path / "pick.zarr",
            CollectConfig(skill="pick", episodes=2, image_size=24),
            on_skip=lambda seed, outcome, reason: passed_over.append((seed, outcome, reason)),
        )
    assert store.episode_seeds.tolist() == [0, 2]
    ((seed, outcome, reason),) = passed_over
    assert (seed, outcome) == (1, "unstable")
    assert reason.startswith("SimulationError: the simulation went unstable during step 1"), reason
    assert "seed 1 skipped" in caplog.text and "mjWARN_BADQACC" in caplog.text


def test_the_cli_counts_the_candidates_passed_over(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    import skillpoint.data.collect as module
    from skillpoint.cli import app

    def fake_collect(out, config, on_episode=None, workers=1, ray=None, on_skip=None):
        for seed, outcome in ((0, "unstable"), (1, "failed"), (3, "unstable"), (4, "skipped")):
            on_skip(seed, outcome, "why")
        return DemoStore.create(out, task="t", skill="pick", cameras={"wrist": {}}, control_hz=10.0)

    monkeypatch.setattr(module, "collect", fake_collect)
    result = CliRunner().invoke(app, ["collect", "--skill", "pick", "--out", str(tmp_path / "a.zarr")])
    assert result.exit_code == 0, result.output
    assert "passed over: 1 set-up skipped, 1 failed, 2 unstable (seeds 0, 3)" in result.output


def test_corrective_data_records_the_experts_steps_from_where_a_policy_left_the_skill(tmp_path, train_tiny):
    from skillpoint.data.store import DemoStore, merge_stores

    demos = collect(tmp_path / "pick.zarr", CollectConfig(skill="pick", episodes=2, image_size=24))
    ckpt = train_tiny(demos.path, tmp_path / "ckpt")
    config = CollectConfig(skill="pick", episodes=2, image_size=24, seed=50, corrective=str(ckpt))
    passed_over = []
    rounds = collect(tmp_path / "r1.zarr", config, on_skip=lambda *s: passed_over.append(s))
    assert rounds.n_episodes == 2
    assert rounds.attrs["config"]["corrective"] == str(ckpt)
    spec_steps = get_skill_spec("pick").steps
    for i in range(2):
        episode = rounds.episode(i)
        n = len(episode["action"])
        # the policy acted 4-12 of the skill's steps; the expert's rest is what was recorded
        assert spec_steps - 12 <= n <= spec_steps - 4
        # its relative pose is the skill's: not zero at the first recorded step (the policy moved)
        assert np.abs(episode["ee_pose_rel"][0]).max() > 0
    assert "starts" not in demos.attrs["config"] and "corrective" not in demos.attrs["config"]
    merged = merge_stores(tmp_path / "all.zarr", [demos.path, rounds.path])
    assert merged.n_episodes == 4 and merged.n_steps == demos.n_steps + rounds.n_steps
    assert [c["path"] for c in merged.attrs["config"]["merged"]] == [str(demos.path), str(rounds.path)]
    with pytest.raises(DatasetError, match="differs"):
        place = collect(tmp_path / "place.zarr", CollectConfig(skill="place", episodes=1, image_size=24))
        merge_stores(tmp_path / "bad.zarr", [demos.path, place.path])
    assert DemoStore.open(tmp_path / "all.zarr").n_episodes == 4


def test_corrective_data_is_for_pick_and_insert_only():
    with pytest.raises(ConfigError, match="pick and insert"):
        CollectConfig(skill="place", corrective="ckpt/place")
