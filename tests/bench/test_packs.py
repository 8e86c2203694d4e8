import pytest

from skillpoint.bench.packs import export_scene_packs
from skillpoint.perception.markers import mark
from skillpoint.perception.oracle import OraclePointer
from skillpoint.reasoning.rule import RuleReasoner
from skillpoint.scenepack import load_scene_pack, score_decision


def test_exported_packs_load_and_the_rule_baseline_scores_them(tmp_path):
    packs = export_scene_packs("gear-3-shuffled", 4, tmp_path, first_seed=2, image_size=160)
    assert [p.name.split("-")[-1] for p in packs] == ["pick", "insert", "pick", "insert"]
    for pack in packs:
        spec, images = load_scene_pack(pack)
        assert images.depth is not None and images.camera is not None
        assert spec.question in ("pick", "insert")
        if spec.question == "insert":
            assert spec.holding is not None and len(spec.accept.target) == 1
        else:
            assert spec.holding is None and spec.accept.object
        result = OraclePointer(spec.points).point(images, spec.objects, spec.locations)
        scene = mark(images, result, spec.objects, spec.locations)
        decision = RuleReasoner().decide(scene, spec.context())
        assert score_decision(decision, scene, spec), (pack.name, decision)


@pytest.mark.parametrize("noise", ["8", "mask"])
def test_the_rule_baseline_stays_right_on_packs_whose_points_carry_pointing_error(tmp_path, noise):
    """Exported packs (the 512-px scene camera) with 8 px Gaussian error on every point, or points
    drawn anywhere inside the part's mask: every pick and insert decision is still accepted."""
    from skillpoint.perception.noise import NoisyPointer, PointNoise
    from skillpoint.scenepack import PackTruth

    packs = export_scene_packs("gear-3-shuffled", 6, tmp_path, first_seed=11, image_size=512)
    results = []
    for pack in packs:
        spec, images = load_scene_pack(pack)
        masks = PackTruth(spec, pack).part_masks
        for draw in range(5):
            pointer = NoisyPointer(OraclePointer(spec.points), PointNoise.parse(noise), draw, masks)
            result = pointer.point(images, spec.objects, spec.locations)
            assert result.perturbed and {p.what for p in result.perturbed} <= {"moved", "no mask"}
            scene = mark(images, result, spec.objects, spec.locations)
            decision = RuleReasoner().decide(scene, spec.context())
            results.append(score_decision(decision, scene, spec))
    assert len(results) == 30 and all(results), results


@pytest.mark.slow
def test_misplaced_packs_ask_every_question_and_the_baselines_answer_them_all(tmp_path):
    """gear-3-misplaced: the take-off-first pick, place (a swapped pair's detour), insert and done."""
    packs = export_scene_packs("gear-3-misplaced", 22, tmp_path, first_seed=0, image_size=160)
    questions = [load_scene_pack(p)[0].question for p in packs]
    assert {"pick", "place", "insert", "done"} <= set(questions)
    for pack in packs:
        spec, images = load_scene_pack(pack)
        assert spec.spots == ["table spot A", "table spot B", "table spot C"]
        result = OraclePointer(spec.points).point(images, spec.objects, spec.locations)
        scene = mark(images, result, spec.objects, spec.locations)
        decision = RuleReasoner().decide(scene, spec.context())
        assert score_decision(decision, scene, spec), (pack.name, decision)
        if spec.question == "place":
            assert set(spec.accept.target) <= set(spec.spots) and spec.holding is not None


@pytest.mark.slow
def test_stacked_packs_carry_the_order_and_the_baselines_answer_them_all(tmp_path):
    """gear-3-stacked: the spacer ring is hidden on the goal image, so the pack says the order (`under`)
    and the rule baseline takes it from there: every pick, insert and done is accepted, and no pick
    question accepts the gear that waits for its spacer while the spacer is not on."""
    packs = export_scene_packs("gear-3-stacked", 18, tmp_path, first_seed=0, image_size=160)
    assert len(packs) == 18
    questions = [load_scene_pack(p)[0].question for p in packs]
    assert questions.count("done") == 2 and questions.count("insert") == 8
    saw_spacer_pick = False
    for pack in packs:
        spec, images = load_scene_pack(pack)
        ((lower, upper),) = spec.under
        assert lower == "spacer ring" and "spacer ring goes onto the shaft of the" in spec.instruction
        assert lower not in spec.points["goal"]
        if spec.question == "pick" and lower in spec.accept.object:
            saw_spacer_pick = True
            assert upper not in spec.accept.object
        result = OraclePointer(spec.points).point(images, spec.objects, spec.locations)
        scene = mark(images, result, spec.objects, spec.locations)
        decision = RuleReasoner().decide(scene, spec.context())
        assert score_decision(decision, scene, spec), (pack.name, decision)
    assert saw_spacer_pick


def test_a_decision_on_a_pack_checks_its_points_as_the_loop_does(tmp_path):
    """A point put on another part (an identity error) is moved back by the loop's identity check,
    which a pack runs from its depth and cell file; without the cell it is marked where it fell."""
    import json

    import numpy as np

    from skillpoint.decide import decide_pack
    from skillpoint.scenepack import load_pack_cell

    (pack,) = export_scene_packs("gear-3-shuffled", 1, tmp_path, first_seed=2, image_size=256)
    scene_file = pack / "scene.json"
    raw = json.loads(scene_file.read_text())
    assert raw["cell"] == "cell.toml" and raw["goal_depth"] == "goal_depth.npy"
    current = raw["points"]["current"]
    true_small = np.array(current["small gear"])
    current["small gear"] = current["medium gear"]  # the small gear's name on the medium gear
    scene_file.write_text(json.dumps(raw))
    spec, images = load_scene_pack(pack)
    assert images.goal_depth is not None
    cell = load_pack_cell(pack, spec)
    assert cell is not None and "small gear" in cell.parts

    def small_marker(result):
        (m,) = [m for m in result.scene.in_image("current") if m.label == "small gear"]
        return np.array([m.u, m.v])

    unchecked = decide_pack(spec, images, OraclePointer(spec.points), RuleReasoner())
    checked = decide_pack(spec, images, OraclePointer(spec.points), RuleReasoner(), cell)
    assert unchecked.identity == () and "identity" not in unchecked.timings_s
    np.testing.assert_allclose(small_marker(unchecked), current["medium gear"])
    (check,) = [c for c in checked.identity if c.label == "small gear" and c.image == "current"]
    assert check.action == "moved" and "identity" in checked.timings_s
    assert np.linalg.norm(small_marker(checked) - true_small) < 6  # back on the small gear (px)
    assert checked.summary()["identity"] == [c.to_dict() for c in checked.identity]
