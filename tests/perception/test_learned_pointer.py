"""The learned pointer's runtime: peak -> pixel, closed vocabulary, missing below threshold, checkpoints.

A tiny stand-in trunk (average pooling with an identity) keeps these tests fast; the real trunk is
trained and scored in tests/pointer/test_train.py.
"""

import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from skillpoint.errors import CheckpointError, ConfigError
from skillpoint.perception.learned_pointer import (
    NOT_TRAINED,
    LearnedPointer,
    LearnedPointerConfig,
    PatchFeatures,
    build_head,
    cell_to_pixel,
    load_learned_pointer,
    pixel_to_cell,
    refine_peak,
    save_learned_pointer,
)
from skillpoint.types import SceneImages

NAMES = ("small gear", "left shaft")


class PoolTrunk(nn.Module):
    """A frozen 'trunk' with the real one's interface: a stride-8 block, a stride-16 output, an identity."""

    def __init__(self, input_size: int, weights: str = "pool-v1") -> None:
        super().__init__()
        self.blocks = nn.ModuleList([nn.AvgPool2d(8)])  # (N, 3, S/8, S/8)
        self.out_channels = 3
        self.input_size = input_size
        self.identity = {"encoder": "pool", "weights": weights, "input_size": input_size, "layer": "pool"}

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = self.blocks[0](images.float() / 255.0)
        return F.avg_pool2d(x, 2)  # (N, 3, S/16, S/16)


def _pointer(confidence_logits=(5.0, -5.0), input_size=64) -> LearnedPointer:
    """A pointer whose logit maps are constant: name k's confidence is sigmoid(confidence_logits[k])."""
    config = LearnedPointerConfig(names=NAMES, encoder="pool", input_size=input_size, fine_block=0, hidden=8)
    features = PatchFeatures(PoolTrunk(input_size), config)
    head = build_head(features.channels, config)
    last = head[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.tensor(confidence_logits))
    return LearnedPointer(config, features, head, source="test")


def _images(size=96) -> SceneImages:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (size, size, 3), dtype=np.uint8)
    return SceneImages(images={"object": image, "current": image, "goal": image})


@pytest.mark.parametrize("true", [(7.0, 3.0), (7.3, 3.45), (6.6, 2.55), (10.2, 6.7)])
def test_the_parabola_finds_a_gaussian_heatmaps_peak_between_cells(true):
    ys, xs = np.mgrid[0:9, 0:12]  # 9 rows, 12 columns: x is the column, y the row
    log_probs = -((xs - true[0]) ** 2 + (ys - true[1]) ** 2) / (2 * 0.8**2)
    # a Gaussian is a parabola in log space: the vertex is the true peak exactly, on each axis
    assert refine_peak(log_probs) == pytest.approx(true, abs=1e-9)


@pytest.mark.parametrize(("true", "peak"), [((-0.3, 5.2), (0.0, 5.2)), ((4.6, 8.4), (4.6, 8.0))])
def test_at_the_border_the_peak_stays_at_the_cell_centre_on_that_axis_alone(true, peak):
    ys, xs = np.mgrid[0:9, 0:12]
    log_probs = -((xs - true[0]) ** 2 + (ys - true[1]) ** 2) / (2 * 0.8**2)
    # argmax in column 0 (first case) or row 8, the last (second): that axis has one neighbour
    assert refine_peak(log_probs) == pytest.approx(peak, abs=1e-9)


def test_the_peak_moves_by_the_vertex_of_the_parabola_through_its_neighbours_on_each_axis():
    log_probs = np.full((5, 7), -10.0)  # 5 rows, 7 columns
    log_probs[2, 4] = 0.0  # the argmax: column 4, row 2
    log_probs[2, 3], log_probs[2, 5] = -1.0, -3.0  # left, right
    log_probs[1, 4], log_probs[3, 4] = -2.0, -1.0  # above, below
    # x: 0.5 * (a - c) / (a - 2b + c) = 0.5 * (-1 + 3) / (-1 - 0 - 3) = -0.25: towards the left
    # y: 0.5 * (-2 + 1) / (-2 - 0 - 1) = +1/6: towards the row below
    assert refine_peak(log_probs) == pytest.approx((3.75, 2 + 1 / 6), abs=1e-12)


def test_a_flat_heatmap_points_at_the_argmax_cell_centre():
    assert refine_peak(np.zeros((3, 5))) == (0.0, 0.0)  # every cell the max: the first one
    isolated = np.full((4, 6), -np.inf)
    isolated[1, 3] = 0.0  # column 3, row 1; no finite neighbour: no parabola on either axis
    assert refine_peak(isolated) == (3.0, 1.0)


def test_cells_and_pixels_map_both_ways_and_cell_centres_are_pixel_block_centres():
    # cell 0 of an 8-cell map over a 64-px image covers pixels 0..7: its centre is pixel 3.5
    assert cell_to_pixel(0.0, 0.0, 8, 64, 64) == (3.5, 3.5)
    assert cell_to_pixel(7.0, 7.0, 8, 64, 64) == (59.5, 59.5)
    u, v = cell_to_pixel(2.3, 5.7, 32, 512, 512)
    assert pixel_to_cell(u, v, 32, 512, 512) == pytest.approx((2.3, 5.7))


def test_a_name_outside_the_vocabulary_is_missing_with_that_reason_never_guessed():
    pointer = _pointer()
    result = pointer.point(_images(), ["small gear", "medium gear"], ["left shaft"])
    found = {(p.image, p.label) for p in result.points}
    assert ("current", "small gear") in found
    assert {("object", "medium gear"), ("current", "medium gear"), ("goal", "medium gear")} <= set(
        result.missing
    )
    record = json.loads(next(c for c in result.calls if c.prompt.startswith("current")).response)
    assert record["medium gear"] == {"missing": NOT_TRAINED}
    assert all(c.backend == "learned" and c.model == "test" for c in result.calls)


def test_below_the_threshold_a_name_is_missing_and_the_record_says_its_confidence():
    pointer = _pointer(confidence_logits=(5.0, -5.0))
    result = pointer.point(_images(), ["small gear"], ["left shaft"])
    assert ("current", "left shaft") in result.missing and ("goal", "left shaft") in result.missing
    record = json.loads(next(c for c in result.calls if c.prompt.startswith("goal")).response)
    assert record["left shaft"]["missing"].startswith("confidence 0.007 below the threshold 0.5")
    assert record["small gear"]["confidence"] == pytest.approx(0.9933, abs=1e-4)
    # a lower threshold lets the same network report it
    lenient = pointer.with_threshold(0.001).point(_images(), ["small gear"], ["left shaft"])
    assert ("current", "left shaft") not in lenient.missing


class PeakHead(nn.Module):
    """A head whose logit maps ignore the features: name 0 a Gaussian bump at (x, y) cells, confident."""

    def __init__(self, x: float, y: float, grid: int = 8) -> None:
        super().__init__()
        ys, xs = torch.meshgrid(torch.arange(grid), torch.arange(grid), indexing="ij")
        bump = 10.0 - ((xs - x) ** 2 + (ys - y) ** 2) / (2 * 0.8**2)  # (grid, grid), rows are y
        self.register_buffer("maps", torch.stack([bump, torch.full_like(bump, -10.0)]).float())

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.maps.expand(features.shape[0], -1, -1, -1)  # (N, K=2, grid, grid)


def test_points_are_in_the_original_images_pixels_whatever_the_input_size():
    pointer = _pointer(input_size=64)  # grid 8
    pointer = LearnedPointer(pointer.config, pointer.features, PeakHead(5.25, 2.3), source="test")
    image = np.zeros((96, 160, 3), np.uint8)  # 160 wide, 96 high: a cell is 20 x 12 px
    result = pointer.point(
        SceneImages({"object": image, "current": image, "goal": image}), ["small gear"], []
    )
    p = next(p for p in result.points if p.image == "object")
    # u = (5.25 + 0.5) * 160 / 8 - 0.5 = 114.5; v = (2.3 + 0.5) * 96 / 8 - 0.5 = 33.1
    assert (p.u, p.v) == pytest.approx((114.5, 33.1), abs=1e-3)


def test_a_checkpoint_round_trip_gives_the_same_heatmaps(tmp_path):
    pointer = _pointer()
    with torch.no_grad():
        for p in pointer.head.parameters():
            p.add_(torch.randn_like(p) * 0.1)
    save_learned_pointer(tmp_path, pointer.config, pointer.head, pointer.features.identity, extra={"a": 1})
    meta = json.loads((tmp_path / "config.json").read_text())
    assert meta["pointer"]["names"] == list(NAMES) and meta["trunk"]["fine_block"] == "blocks[0]"
    assert meta["extra"] == {"a": 1}
    loaded = load_learned_pointer(tmp_path, lambda encoder, size: PoolTrunk(size))
    image = _images().images["current"]
    want, got = pointer.heatmaps([image])[0], loaded.heatmaps([image])[0]
    np.testing.assert_allclose(got.log_probs, want.log_probs, atol=1e-6)
    np.testing.assert_allclose(got.confidence, want.confidence, atol=1e-6)
    assert loaded.config == pointer.config


def test_a_checkpoint_of_other_trunk_weights_is_refused(tmp_path):
    pointer = _pointer()
    save_learned_pointer(tmp_path, pointer.config, pointer.head, pointer.features.identity)
    with pytest.raises(CheckpointError, match=r"was trained on the frozen trunk .*pool-v1.*retrain"):
        load_learned_pointer(tmp_path, lambda encoder, size: PoolTrunk(size, weights="pool-v2"))


def test_a_missing_or_corrupt_checkpoint_says_how_to_make_one(tmp_path):
    with pytest.raises(CheckpointError, match=r"no learned pointer at .*skillpoint pointer train"):
        load_learned_pointer(tmp_path, lambda encoder, size: PoolTrunk(size))
    pointer = _pointer()
    save_learned_pointer(tmp_path, pointer.config, pointer.head, pointer.features.identity)
    (tmp_path / "model.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(CheckpointError, match="cannot be read"):
        load_learned_pointer(tmp_path, lambda encoder, size: PoolTrunk(size))


def test_the_config_refuses_what_cannot_run():
    with pytest.raises(ConfigError, match="vocabulary"):
        LearnedPointerConfig(names=("a", "a"))
    with pytest.raises(ConfigError, match="multiple of 16"):
        LearnedPointerConfig(names=("a",), input_size=100)
    with pytest.raises(ConfigError, match="threshold"):
        LearnedPointerConfig(names=("a",), threshold=1.0)
