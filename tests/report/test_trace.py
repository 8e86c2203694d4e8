import json

import imageio.v2 as imageio
import pytest

from skillpoint.agent import AssemblyAgent
from skillpoint.report.html import render_report
from skillpoint.report.trace import TraceWriter
from skillpoint.sim.env import EnvConfig, GearAssemblyEnv
from skillpoint.sim.oracle import SimTruth
from skillpoint.skills import load_skills
from skillpoint.stages import build_stages


@pytest.fixture
def env():
    e = GearAssemblyEnv(EnvConfig(task="gear-1", scene_size=(128, 128), render_policy_cameras=False))
    e.reset(seed=1)
    yield e
    e.close()


def test_a_run_writes_its_trace_video_and_a_self_contained_report(env, tmp_path):
    stages = build_stages(truth=SimTruth(env))
    pointer, reasoner, locate = stages.pointer, stages.reasoner, stages.locate
    writer = TraceWriter(tmp_path, {"task": "gear-1", "seed": 1, "reasoner": "rule"}, video_size=(64, 64))
    result = AssemblyAgent(
        env, pointer, reasoner, load_skills("scripted"), locate=locate, recorder=writer
    ).run()
    assert result.success
    steps = sorted(p.name for p in (tmp_path / "steps").iterdir())
    assert steps == ["000", "001", "002"]
    first = tmp_path / "steps" / "000"
    for name in (
        "raw_current.png",
        "marked_current.png",
        "markers.json",
        "prompt.txt",
        "decision.json",
        "trajectory.json",
    ):
        assert (first / name).is_file(), name
    decision = json.loads((first / "decision.json").read_text())
    assert decision["decision"]["skill"] == "pick" and decision["outcome"] == "success"
    assert len(json.loads((first / "trajectory.json").read_text())) > 10
    episode = json.loads((tmp_path / "episode.json").read_text())
    assert episode["success"] and episode["ended_by"] == "done"
    frames = imageio.mimread(tmp_path / "episode.mp4", memtest=False)
    assert len(frames) == episode["video_frames"] > 20
    page = (tmp_path / "report.html").read_text()
    assert page.count("<h2>Iteration") == 3
    assert page.count("data:image/jpeg;base64,") == 9  # three marked images per iteration, embedded
    assert "[rule baseline]" in page and "success" in page
    assert 'src="http' not in page  # nothing fetched from the network
    assert 'src="data:video/mp4;base64,' in page  # the video too: the page stands alone
    assert "scored by the observed judge (observed: assembled)" in page
    assert "seen after the skill</th><td>the medium gear seated on the middle shaft" in page


def test_a_half_written_trace_still_renders_as_incomplete(tmp_path):
    (tmp_path / "steps" / "000").mkdir(parents=True)
    (tmp_path / "steps" / "000" / "decision.json").write_text(
        json.dumps({"iteration": 0, "outcome": "failed"})
    )
    (tmp_path / "run.json").write_text(json.dumps({"task": "gear-3", "seed": 0}))
    page = render_report(tmp_path).read_text()
    assert "incomplete" in page and "<h2>Iteration 1 <small>(steps/000/)</small></h2>" in page


def _old_run(out):
    """What a five-iteration gear-2 run left in ``out``, and a file of the user's beside it."""
    for i in range(5):
        (out / "steps" / f"{i:03d}").mkdir(parents=True)
        (out / "steps" / f"{i:03d}" / "decision.json").write_text(json.dumps({"iteration": i}))
    (out / "run.json").write_text(json.dumps({"task": "gear-2", "seed": 0}))
    for name in ("episode.json", "episode.mp4", "report.html"):
        (out / name).write_text("old")
    (out / "notes.txt").write_text("mine")


def test_a_new_trace_clears_what_an_old_run_left_and_nothing_else(env, tmp_path):
    """The old steps/ must not be read back into the new report (it said 3 iterations, showed 5)."""
    _old_run(tmp_path)
    stages = build_stages(truth=SimTruth(env))
    writer = TraceWriter(tmp_path, {"task": "gear-1", "seed": 1}, video_size=None)
    AssemblyAgent(env, stages.pointer, stages.reasoner, load_skills("scripted"), recorder=writer).run()
    assert sorted(p.name for p in (tmp_path / "steps").iterdir()) == ["000", "001", "002"]
    assert (tmp_path / "report.html").read_text().count("<h2>Iteration") == 3
    assert not (tmp_path / "episode.mp4").exists()  # no video this time: the old one is gone too
    assert json.loads((tmp_path / "run.json").read_text())["task"] == "gear-1"
    assert (tmp_path / "notes.txt").read_text() == "mine"
