"""The pointing-error model: seeded, repeatable, and with the statistics it claims."""

import numpy as np
import pytest

from skillpoint.errors import ConfigError
from skillpoint.perception.noise import NoisyPointer, PointNoise, thing_kind
from skillpoint.perception.oracle import OraclePointer
from skillpoint.types import SceneImages

OBJECTS = [f"part {i}" for i in range(40)]
LOCATIONS = ["spot a", "spot b"]


def _images(size=512):
    img = np.zeros((size, size, 3), np.uint8)
    return SceneImages({"object": img, "current": img, "goal": img})


def _truth(size=512):
    """40 parts on a grid well inside the image, two spots."""
    scale = size / 512
    parts = {o: ((100 + 40 * (i % 8)) * scale, (100 + 60 * (i // 8)) * scale) for i, o in enumerate(OBJECTS)}
    spots = {"spot a": (60 * scale, 450 * scale), "spot b": (450 * scale, 450 * scale)}
    return {"current": {**parts, **spots}, "goal": {**parts, **spots}, "object": dict(parts)}


def _offsets(result, truth, image="current"):
    return np.array(
        [
            (p.u - truth[image][p.label][0], p.v - truth[image][p.label][1])
            for p in result.points
            if p.image == image
        ]
    )


def test_parse_label_and_spec_round_trip():
    assert PointNoise.parse("perfect") == PointNoise() and not PointNoise().active
    assert PointNoise.parse("8") == PointNoise("gaussian", 8.0)
    assert PointNoise.parse("mask+miss=0.1") == PointNoise("mask", miss_rate=0.1)
    noise = PointNoise.parse("16+miss=0.1+confusion=0.05")
    assert noise.label() == "gauss 16 px + miss 10% + confusion 5%"
    assert PointNoise.parse(noise.spec()) == noise
    assert PointNoise.parse("mask").label() == "mask" and PointNoise.parse("0").label() == "perfect points"
    # another pointer's points are its own, never "perfect" or "true"
    assert PointNoise.parse("0").label(true_points=False) == "no added error"
    assert PointNoise.parse("0+confusion=0.1").label(true_points=False) == "own points + confusion 10%"
    assert PointNoise.parse("8").label(true_points=False) == "gauss 8 px"
    for bad in ("gauss", "mask+drop=0.1", "8+miss=2", "-3", ""):
        with pytest.raises(ConfigError):
            PointNoise.parse(bad)


def test_draws_are_seeded_by_the_episode_and_the_call_index():
    truth = _truth()

    def run(seed, calls):
        pointer = NoisyPointer(OraclePointer(truth), PointNoise.parse("8+miss=0.2"), seed=seed)
        return [pointer.point(_images(), OBJECTS, LOCATIONS) for _ in range(calls)]

    a, b, c = run(3, 2), run(3, 2), run(4, 1)
    assert a[0].points == b[0].points and a[1].points == b[1].points and a[0].missing == b[0].missing
    assert a[0].points != a[1].points  # the second call draws afresh
    assert a[0].points != c[0].points  # another episode, other draws


@pytest.mark.parametrize("size", [512, 256])
def test_gaussian_error_has_the_stated_std_scaled_to_the_image_width(size):
    truth = _truth(size)
    pointer = NoisyPointer(OraclePointer(truth), PointNoise("gaussian", 8.0), seed=0)
    offsets = np.concatenate(
        [_offsets(pointer.point(_images(size), OBJECTS, LOCATIONS), truth) for _ in range(25)]
    )
    expected = 8.0 * size / 512
    assert offsets.shape == (25 * 42, 2)
    # 1050 draws per axis: the sample std is within 6 % of the true one with overwhelming probability
    np.testing.assert_allclose(offsets.std(axis=0), [expected, expected], rtol=0.06)
    np.testing.assert_allclose(offsets.mean(axis=0), [0.0, 0.0], atol=4 * expected / np.sqrt(len(offsets)))
    # the mean radial error of a 2-D Gaussian is std * sqrt(pi / 2)
    radial = np.linalg.norm(offsets, axis=1).mean()
    assert radial == pytest.approx(expected * np.sqrt(np.pi / 2), rel=0.06)


def test_mask_mode_draws_every_point_inside_the_parts_visible_mask_uniformly():
    truth = {"current": {"disc": (100.0, 100.0), "bar": (300.0, 300.0)}}
    yy, xx = np.mgrid[:512, :512]
    disc = (xx - 100) ** 2 + (yy - 100) ** 2 <= 30**2
    bar = (abs(xx - 320) <= 40) & (abs(yy - 300) <= 4)  # off-centre of the point asked for

    def masks(image, labels):
        return {"disc": disc, "bar": bar}

    pointer = NoisyPointer(OraclePointer(truth), PointNoise("mask"), seed=1, masks=masks)
    pts = [p for _ in range(300) for p in pointer.point(_images(), ["disc", "bar"], []).points]
    inside = [(disc if p.label == "disc" else bar)[round(p.v), round(p.u)] for p in pts]
    assert len(pts) == 600 and np.mean(inside) == 1.0
    bar_u = np.array([p.u for p in pts if p.label == "bar"])
    assert bar_u.mean() == pytest.approx(320.0, abs=3.0)  # the mask's centre, not the asked point's
    assert bar_u.min() < 285 and bar_u.max() > 355  # spread over the whole bar


def test_misses_and_confusions_happen_at_their_rates():
    truth = _truth()
    pointer = NoisyPointer(OraclePointer(truth), PointNoise(miss_rate=0.1, confusion_rate=0.2), seed=5)
    missed = confused = total = 0
    for _ in range(20):
        result = pointer.point(_images(), OBJECTS, LOCATIONS)
        total += len(result.perturbed)
        missed += sum(p.what == "missed" for p in result.perturbed)
        for p in result.perturbed:
            if p.what == "confused":
                confused += 1
                # it lands exactly on another thing of the same kind (a part for a part, a spot for a
                # spot; the real shafts and spots are in the test below)
                assert p.source != p.label and thing_kind(p.source) == thing_kind(p.label)
                assert (p.source in OBJECTS) == (p.label in OBJECTS)
                assert p.uv == truth[p.image][p.source]
    assert total == 20 * (40 * 3 + 2 * 2)
    assert missed / total == pytest.approx(0.1, abs=0.025)
    assert confused / (total - missed) == pytest.approx(0.2, abs=0.035)


def test_mask_mode_needs_masks():
    with pytest.raises(ConfigError, match="visible masks"):
        NoisyPointer(OraclePointer(_truth()), PointNoise("mask"))


def test_points_pushed_off_the_image_are_missing_not_clipped():
    truth = {"current": {"edge": (1.0, 1.0)}}
    pointer = NoisyPointer(OraclePointer(truth), PointNoise("gaussian", 40.0), seed=0)
    results = [pointer.point(_images(), ["edge"], []) for _ in range(50)]
    off = [r for r in results if r.perturbed[0].what == "off image"]
    assert 5 < len(off) < 45  # a 40 px std from a corner pixel leaves the image about 3 times in 4
    assert all(("current", "edge") in r.missing and not r.points for r in off)
    assert all(0 <= p.u <= 511.5 and 0 <= p.v <= 511.5 for r in results for p in r.points)


# The cell's real names: three gears and the spacer ring; three shafts and three table spots.
GEARS = ["small gear", "medium gear", "large gear"]
SHAFTS = ["left shaft", "middle shaft", "right shaft"]
SPOTS = ["table spot A", "table spot B", "table spot C"]


def test_kinds_are_the_things_names_gear_shaft_spot_and_the_spacer_ring_alone():
    assert {thing_kind(label) for label in GEARS} == {"gear"}
    assert {thing_kind(label) for label in SHAFTS} == {"shaft"}
    assert {thing_kind(label) for label in SPOTS} == {"spot"}
    assert thing_kind("spacer ring") == "ring"
    assert thing_kind("part 12") == thing_kind("part 3") == "part"


def test_a_confusion_lands_on_another_thing_of_the_same_kind_and_never_across_kinds():
    """Every point confused (rate 1): a gear for a gear, a shaft for a shaft, a table spot for a table
    spot; never a shaft for a spot or a gear for the spacer ring, which has no partner and keeps its
    own point."""
    objects, locations = [*GEARS, "spacer ring"], [*SHAFTS, *SPOTS]
    labels = [*objects, *locations]
    truth = {"current": {label: (30.0 + 40 * i, 200.0 + 7 * i) for i, label in enumerate(labels)}}
    pointer = NoisyPointer(OraclePointer(truth), PointNoise(confusion_rate=1.0), seed=2)
    sources: dict[str, set[str]] = {label: set() for label in labels}
    for _ in range(60):
        for p in pointer.point(_images(), objects, locations).perturbed:
            sources[p.label].add(p.source)
            assert p.uv == truth["current"][p.source]
    for group in (GEARS, SHAFTS, SPOTS):
        for label in group:
            assert sources[label] == set(group) - {label}, (label, sources[label])  # each partner, no other
    assert sources["spacer ring"] == {"spacer ring"}
    ring = [p for p in pointer.point(_images(), objects, locations).perturbed if p.label == "spacer ring"]
    assert [p.what for p in ring] == ["moved"]  # not confused: nothing of its kind to land on
