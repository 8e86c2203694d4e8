"""`build_stages`: one way to build Stage 1, Stage 2 and locate from `StageOptions`."""

import numpy as np
import pytest

from skillpoint.errors import ConfigError
from skillpoint.perception import MolmoPointer, OpenAIPointer, OraclePointer
from skillpoint.perception.noise import NoisyPointer, PointNoise
from skillpoint.reasoning import OpenAIReasoner, OracleReasoner, RuleReasoner
from skillpoint.scenepack import Accept, PackTruth, ScenePackSpec
from skillpoint.stages import POINTERS, REASONERS, ModelPool, StageOptions, build_stages
from skillpoint.types import Marker

SPEC = dict(environment="sim", objects=["small gear"], locations=["left shaft"], question="pick")


def test_registries_map_each_name_to_a_builder_and_options_name_the_valid_ones():
    assert set(POINTERS) == {"oracle", "molmo", "openai", "learned"}
    assert set(REASONERS) == {"rule", "oracle", "openai"}
    with pytest.raises(ConfigError, match="unknown pointer 'sam'; valid: oracle, molmo, openai, learned"):
        StageOptions(pointer="sam")
    with pytest.raises(ConfigError, match="unknown reasoner 'llama'; valid: openai, rule, oracle"):
        StageOptions(reasoner="llama")


def test_each_name_builds_its_class():
    truth = PackTruth(
        ScenePackSpec(**SPEC, points={"current": {"small gear": (1.0, 2.0)}}, accept=Accept(skill=["pick"]))
    )
    for pointer, cls in (("oracle", OraclePointer), ("molmo", MolmoPointer), ("openai", OpenAIPointer)):
        assert isinstance(build_stages(StageOptions(pointer=pointer, locate="depth"), truth).pointer, cls)
    for reasoner, cls in (("rule", RuleReasoner), ("oracle", OracleReasoner), ("openai", OpenAIReasoner)):
        assert isinstance(build_stages(StageOptions(reasoner=reasoner, locate="depth"), truth).reasoner, cls)


def test_oracles_without_ground_truth_are_refused_with_the_reason():
    bare = PackTruth(ScenePackSpec(**SPEC))
    with pytest.raises(ConfigError, match="needs ground-truth points"):
        build_stages(StageOptions(pointer="oracle", locate="depth"), bare)
    with pytest.raises(ConfigError, match=r"needs accept\.skill"):
        build_stages(StageOptions(pointer="molmo", reasoner="oracle", locate="depth"), bare)
    with pytest.raises(ConfigError, match="needs ground truth"):
        build_stages(StageOptions(pointer="oracle"), None)


def test_locate_modes():
    assert StageOptions().locate == "segment"  # the default: the object the marker lands on
    assert StageOptions(pointer="molmo", locate="depth").locate == "depth"
    with pytest.raises(ConfigError, match="oracle pointer only"):
        StageOptions(pointer="openai", locate="true")
    with pytest.raises(ConfigError, match="locate must be one of segment, depth, true"):
        StageOptions(locate="auto")

    class Truth:
        def ground_truth_points(self):
            return {"current": {"small gear": (1.0, 2.0)}}

        def answer(self, context):
            return ("done", None, None)

        def true_point(self, label):
            return np.array([0.1, 0.2, 0.3])

    stages = build_stages(StageOptions(locate="true"), Truth())
    marker = Marker(1, "current", "small gear", 1.0, 2.0, "object")
    np.testing.assert_array_equal(stages.locate(marker, None), [0.1, 0.2, 0.3])  # no image needed
    assert isinstance(stages.reasoner, RuleReasoner)


def test_the_model_pool_shares_one_client_per_server_and_shifts_the_cache_sample():
    pool = ModelPool()
    options = StageOptions(pointer="openai", reasoner="openai", model="m", base_url="http://localhost:9/v1")
    vlm = options.reasoner_vlm()
    assert pool.client(vlm) is pool.client(vlm)
    a = build_stages(options, None, pool=pool, sample=0)
    b = build_stages(options, None, pool=pool, sample=3)
    assert a.reasoner.client is pool.client(vlm) and b.reasoner.client is pool.client(vlm)
    assert (a.reasoner.sample, b.reasoner.sample) == (0, 3)
    assert (a.pointer.sample, b.pointer.sample) == (0, 3) and b.pointer.client is a.pointer.client


def test_a_point_noise_wraps_any_pointer_and_is_labelled():
    truth = PackTruth(ScenePackSpec(**SPEC, points={"current": {"small gear": (1.0, 2.0)}}))
    stages = build_stages(StageOptions(point_noise="8+miss=0.1", locate="depth"), truth, seed=4)
    assert isinstance(stages.pointer, NoisyPointer) and isinstance(stages.pointer.inner, OraclePointer)
    assert stages.pointer.seed == 4 and stages.pointer.noise == PointNoise("gaussian", 8.0, miss_rate=0.1)
    options = StageOptions(point_noise="8+miss=0.1")
    assert options.settings()["point_noise_label"] == "gauss 8 px + miss 10%"
    assert (
        options.label()
        == "oracle pointer (gauss 8 px + miss 10%, segment locate) + rule reasoner, observed judge"
    )
    assert not isinstance(build_stages(StageOptions(locate="depth"), truth).pointer, NoisyPointer)
    with pytest.raises(ConfigError, match="no masks"):  # a pack exported without masks.npz
        build_stages(StageOptions(point_noise="mask", locate="depth"), truth)


def test_whatever_reads_the_simulators_truth_makes_the_stages_a_baseline_and_says_so():
    """A learned pointer, a model reasoner and the observed judge read no truth: the proposed system.
    Mask noise redraws its points in the simulator's masks, the sim judge reads the simulator's
    outcome: each is named, and either makes the stages a baseline."""
    model = dict(pointer="learned", pointer_model="ckpt", reasoner="openai", model="gpt-4.1")
    own = StageOptions(**model)
    assert own.reads_truth == () and not own.baseline
    masked = StageOptions(**model, point_noise="mask+miss=0.1")
    assert masked.reads_truth == ("mask noise (points redrawn in the simulator's masks)",)
    assert masked.baseline and masked.noise_label() == "mask (simulator masks) + miss 10%"
    judged = StageOptions(**model, judge="sim")
    assert judged.reads_truth == ("the sim judge (the simulator's outcome)",) and judged.baseline
    assert StageOptions(**{**model, "reasoner": "rule"}).baseline  # no model: a baseline, no truth read
    oracle = StageOptions(point_noise="mask", locate="true")
    assert oracle.noise_label() == "mask"  # the oracle's points are the simulator's either way
    assert oracle.reads_truth == (
        "the oracle pointer (true points)",
        "mask noise (points redrawn in the simulator's masks)",
        "the true locate (the simulator's positions)",
    )
