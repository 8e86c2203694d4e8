import numpy as np
import pytest

from skillpoint.errors import DecisionError, ModelOutputError
from skillpoint.perception import mark
from skillpoint.primitives import PRIMITIVES
from skillpoint.reasoning import (
    LabelAnswer,
    OracleReasoner,
    RuleConfig,
    RuleReasoner,
    check_decision,
    parse_decision,
)
from skillpoint.types import DecisionContext, Point, PointingResult, SceneImages

OBJECTS = ("small gear", "medium gear", "large gear")
LOCATIONS = ("left shaft", "middle shaft", "right shaft")
SHAFTS = {"left shaft": (180.0, 140.0), "middle shaft": (256.0, 140.0), "right shaft": (332.0, 140.0)}
GOAL = {"small gear": "left shaft", "medium gear": "middle shaft", "large gear": "right shaft"}


def scene(current_parts, goal=GOAL, size=512):
    """A marked scene: parts at pixels on the current image, on their shafts on the goal image."""
    img = np.full((size, size, 3), 128, np.uint8)
    pts = [Point("object", o, 60.0 + 100 * i, 60.0) for i, o in enumerate(OBJECTS)]
    pts += [Point("current", o, *uv) for o, uv in current_parts.items()]
    pts += [Point("current", s, *uv) for s, uv in SHAFTS.items()]
    pts += [Point("goal", o, *SHAFTS[s]) for o, s in goal.items()]
    pts += [Point("goal", s, *uv) for s, uv in SHAFTS.items()]
    images = SceneImages({"object": img, "current": img, "goal": img})
    return mark(images, PointingResult(points=tuple(pts)), OBJECTS, LOCATIONS)


def ctx(holding=None):
    return DecisionContext("Assemble the gears.", OBJECTS, LOCATIONS, holding=holding)


def marker_id(sc, image, label):
    return next(m.id for m in sc.in_image(image) if m.label == label)


ON_TABLE = {"small gear": (100.0, 400.0), "medium gear": (250.0, 420.0), "large gear": (400.0, 400.0)}


def test_rule_picks_the_first_unfinished_part_in_task_order():
    sc = scene(ON_TABLE)
    d = RuleReasoner().decide(sc, ctx())
    assert (d.skill, d.object_id, d.target_id) == ("pick", marker_id(sc, "current", "small gear"), None)
    assert d.rationale.startswith("[rule baseline]")
    assert check_decision(d.skill, d.object_id, d.target_id, sc, None) == []


def test_rule_skips_finished_parts():
    parts = {**ON_TABLE, "small gear": (181.0, 141.0)}  # within tolerance of its shaft
    sc = scene(parts)
    assert RuleReasoner().decide(sc, ctx()).object_id == marker_id(sc, "current", "medium gear")


def test_rule_inserts_a_held_gear_at_the_location_nearest_its_goal():
    parts = {**ON_TABLE, "large gear": (300.0, 250.0)}  # in the gripper, in the air
    sc = scene(parts)
    d = RuleReasoner().decide(sc, ctx(holding="large gear"))
    assert d.skill == "insert"
    assert d.target_id == marker_id(sc, "current", "right shaft")
    assert d.object_id == marker_id(sc, "current", "large gear")
    assert check_decision(d.skill, d.object_id, d.target_id, sc, "large gear") == []
    assert RuleReasoner(RuleConfig(held_skill="place")).decide(sc, ctx(holding="large gear")).skill == "place"


def test_rule_says_done_when_every_part_is_at_its_goal():
    parts = {o: SHAFTS[s] for o, s in GOAL.items()}
    d = RuleReasoner().decide(scene(parts), ctx())
    assert (d.skill, d.object_id, d.target_id) == ("done", None, None)


def test_rule_moves_a_gear_off_the_wrong_shaft_first():
    # the small gear sits on the large gear's shaft: it must come off before the large gear can go there
    parts = {
        "small gear": SHAFTS["right shaft"],
        "medium gear": SHAFTS["middle shaft"],
        "large gear": (400.0, 400.0),
    }
    sc = scene(parts)
    d = RuleReasoner().decide(sc, ctx())
    assert d.object_id == marker_id(sc, "current", "small gear")
    assert "large gear" in d.rationale


def test_rule_trusts_where_its_own_insert_put_a_gear_over_the_marker_label():
    from skillpoint.types import HistoryEntry

    # The 'left shaft' marker was on the middle shaft when the small gear was inserted: the outcome
    # check saw it seated on the middle shaft, so it is not finished, however its markers look now.
    parts = {o: SHAFTS[s] for o, s in GOAL.items()}
    sc = scene(parts)
    wrong = HistoryEntry(1, "insert", "small gear", "left shaft", "success", "seated", "middle shaft")
    context = DecisionContext("Assemble the gears.", OBJECTS, LOCATIONS, history=(wrong,))
    d = RuleReasoner().decide(sc, context)
    assert (d.skill, d.object_id) == ("pick", marker_id(sc, "current", "small gear"))
    assert "went onto the middle shaft; its goal is the left shaft" in d.rationale
    right = HistoryEntry(3, "insert", "small gear", "left shaft", "success", "seated", "left shaft")
    context = DecisionContext("Assemble the gears.", OBJECTS, LOCATIONS, history=(wrong, right))
    assert RuleReasoner().decide(sc, context).skill == "done"


def test_rule_sees_a_seated_gear_knocked_off_its_shaft():
    from skillpoint.types import HistoryEntry

    parts = {o: SHAFTS[s] for o, s in GOAL.items()} | {"medium gear": (250.0, 420.0)}  # on the table
    sc = scene(parts)
    seated = HistoryEntry(1, "insert", "medium gear", "middle shaft", "success", "seated", "middle shaft")
    d = RuleReasoner().decide(sc, DecisionContext("Assemble.", OBJECTS, LOCATIONS, history=(seated,)))
    assert (d.skill, d.object_id) == ("pick", marker_id(sc, "current", "medium gear"))
    assert "knocked off" in d.rationale


def test_rule_matching_survives_pixel_noise_that_a_pixel_tolerance_does_not():
    """Markers 20 px off (more than the old 7 px tolerance) still say which shaft each gear is at."""
    parts = {
        "small gear": (SHAFTS["left shaft"][0] + 20, SHAFTS["left shaft"][1] - 15),
        "medium gear": (SHAFTS["middle shaft"][0] - 18, SHAFTS["middle shaft"][1] + 16),
        "large gear": (SHAFTS["right shaft"][0] + 12, SHAFTS["right shaft"][1] + 20),
    }
    assert RuleReasoner().decide(scene(parts), ctx()).skill == "done"


def test_rule_trusts_a_failed_insert_over_markers_that_look_seated():
    from skillpoint.types import HistoryEntry

    parts = {o: SHAFTS[s] for o, s in GOAL.items()}  # every marker on its goal pixel
    sc = scene(parts)
    failed = HistoryEntry(3, "insert", "medium gear", "middle shaft", "failed", "not seated")
    context = DecisionContext("Assemble the gears.", OBJECTS, LOCATIONS, history=(failed,))
    d = RuleReasoner().decide(sc, context)
    assert (d.skill, d.object_id) == ("pick", marker_id(sc, "current", "medium gear"))
    assert "last insert failed" in d.rationale
    # a later successful insert of the same gear settles it
    retried = HistoryEntry(5, "insert", "medium gear", "middle shaft", "success")
    context = DecisionContext("Assemble the gears.", OBJECTS, LOCATIONS, history=(failed, retried))
    assert RuleReasoner().decide(sc, context).skill == "done"


def test_rule_cannot_decide_without_the_markers_it_needs():
    parts = dict(ON_TABLE)
    del parts["medium gear"]
    # a missing part is skipped while another unfinished one is visible
    assert RuleReasoner().decide(scene(parts), ctx()).object_id == marker_id(
        scene(parts), "current", "small gear"
    )
    # the only unfinished part is not visible: no decision (the loop looks again)
    parts = {"small gear": SHAFTS["left shaft"], "large gear": SHAFTS["right shaft"]}
    with pytest.raises(DecisionError, match="cannot tell whether the medium gear is finished"):
        RuleReasoner().decide(scene(parts), ctx())
    with pytest.raises(DecisionError, match="no marker on the goal image"):
        RuleReasoner().decide(scene(ON_TABLE, goal={"small gear": "left shaft"}), ctx(holding="large gear"))


def test_validation_messages():
    sc = scene(ON_TABLE)
    small = marker_id(sc, "current", "small gear")
    shaft = marker_id(sc, "current", "left shaft")
    goal_small = marker_id(sc, "goal", "small gear")
    assert check_decision("pick", small, None, sc, None) == []
    assert "not a primitive" in check_decision("grasp", small, None, sc, None)[0]
    (err,) = check_decision("pick", goal_small, None, sc, None)
    assert (
        "not a marker on the current image (it is on another image)" in err and f"{small} (small gear" in err
    )
    (err,) = check_decision("pick", shaft, None, sc, None)
    assert "a location" in err and "needs an object marker" in err
    assert "needs object_id" in check_decision("pick", None, None, sc, None)[0]
    assert "takes no object_id" in check_decision("done", small, None, sc, None)[0]
    assert "empty gripper" in check_decision("pick", small, None, sc, "large gear")[0]
    assert "needs a held part" in check_decision("insert", None, shaft, sc, None)[0]
    assert "needs target_id" in check_decision("insert", None, None, sc, "small gear")[0]
    assert "not a marker" in check_decision("insert", None, 999, sc, "small gear")[0]


def test_parse_decision_accepts_prose_and_digit_strings():
    sc = scene(ON_TABLE)
    small = marker_id(sc, "current", "small gear")
    d = parse_decision(
        f'I will pick it.\n```json\n{{"skill": "PICK", "object_id": "{small}", "target_id": null, '
        '"reasoning": "small first"}\n```',
        sc,
        None,
    )
    assert (d.skill, d.object_id, d.rationale) == ("pick", small, "small first")
    for bad in [
        '{"skill": "pick", "object_id": true}',
        '{"object_id": 3}',
        '{"skill": "pick", "object_id": 2.5}',
        "",
    ]:
        with pytest.raises(ModelOutputError):
            parse_decision(bad, sc, None)


def test_oracle_maps_labels_to_current_marker_ids():
    sc = scene(ON_TABLE)
    seen = []

    def answer(context):
        seen.append(context.holding)
        return LabelAnswer("insert", "large gear", "right shaft")

    d = OracleReasoner(answer).decide(sc, ctx(holding="large gear"))
    assert (d.skill, d.object_id, d.target_id) == (
        "insert",
        marker_id(sc, "current", "large gear"),
        marker_id(sc, "current", "right shaft"),
    )
    assert seen == ["large gear"] and d.rationale.startswith("[oracle baseline]")
    pick = OracleReasoner(lambda c: LabelAnswer("pick", "medium gear"))
    assert pick.decide(sc, ctx()).object_id == marker_id(sc, "current", "medium gear")


def test_oracle_fails_clearly_when_the_pointer_missed_the_part():
    parts = dict(ON_TABLE)
    del parts["medium gear"]
    oracle = OracleReasoner(lambda c: ("pick", "medium gear", None))
    with pytest.raises(DecisionError, match="no object marker for the medium gear"):
        oracle.decide(scene(parts), ctx())
    with pytest.raises(DecisionError, match="empty gripper"):
        oracle.decide(scene(ON_TABLE), ctx(holding="small gear"))


def test_every_primitive_has_a_validation_path():
    sc = scene(ON_TABLE)
    for name, p in PRIMITIVES.items():
        obj = marker_id(sc, "current", "small gear") if p.object_id == "required" else None
        tgt = marker_id(sc, "current", "left shaft") if p.target_id == "required" else None
        holding = "small gear" if p.needs_held_object else None
        assert check_decision(name, obj, tgt, sc, holding) == [], name


SPOTS = {"table spot A": (80.0, 470.0), "table spot B": (440.0, 470.0)}


def spot_scene(current_parts, goal=GOAL):
    """`scene` plus two free table spots on the current image."""
    base = scene(current_parts, goal)
    extra = [Point("current", s, *uv) for s, uv in SPOTS.items()]
    pts = [Point(m.image, m.label, m.u, m.v) for m in base.markers] + extra
    img = base.images["current"]
    return mark(
        SceneImages({"object": img, "current": img, "goal": img}),
        PointingResult(points=tuple(pts)),
        OBJECTS,
        (*LOCATIONS, *SPOTS),
    )


def spot_ctx(holding=None, history=()):
    return DecisionContext("Assemble.", OBJECTS, (*LOCATIONS, *SPOTS), holding, tuple(history), tuple(SPOTS))


def test_place_must_target_a_table_spot_and_insert_a_fixture():
    sc = spot_scene(ON_TABLE)
    shaft, spot = marker_id(sc, "current", "left shaft"), marker_id(sc, "current", "table spot A")
    (err,) = check_decision("place", None, shaft, sc, "small gear", tuple(SPOTS))
    assert err == (
        f"target_id {shaft} marks 'left shaft', a fixture; place puts a part down on a free table spot "
        "(table spot A, table spot B): give a spot marker, or insert it there"
    )
    (err,) = check_decision("insert", None, spot, sc, "small gear", tuple(SPOTS))
    assert "marks 'table spot A', a table spot; insert needs a fixture (a shaft)" in err
    assert check_decision("place", None, spot, sc, "small gear", tuple(SPOTS)) == []
    assert check_decision("insert", None, shaft, sc, "small gear", tuple(SPOTS)) == []
    # a task without spots places anywhere, as before
    assert check_decision("place", None, shaft, sc, "small gear") == []


def test_rule_puts_a_held_gear_down_on_a_free_spot_while_its_goal_is_taken():
    # the medium gear sits on the small gear's goal (left); the small gear is held
    parts = {"medium gear": SHAFTS["left shaft"], "large gear": ON_TABLE["large gear"]}
    d = RuleReasoner().decide(spot_scene(parts), spot_ctx(holding="small gear"))
    sc = spot_scene(parts)
    assert (d.skill, d.target_id) == ("place", marker_id(sc, "current", "table spot A"))
    assert "taken by the medium gear" in d.rationale
    # once the left shaft is free, the held gear goes straight on
    parts = {"medium gear": ON_TABLE["medium gear"], "large gear": ON_TABLE["large gear"]}
    d = RuleReasoner().decide(spot_scene(parts), spot_ctx(holding="small gear"))
    assert (d.skill, d.target_id) == ("insert", marker_id(spot_scene(parts), "current", "left shaft"))


def test_rule_takes_a_swapped_pair_apart_in_an_order_that_finishes():
    """Small and medium swapped on each other's shafts: pick one, put it down (its goal is taken),
    insert the other, then the first; never insert onto a taken shaft."""
    parts = {
        "small gear": SHAFTS["middle shaft"],
        "medium gear": SHAFTS["left shaft"],
        "large gear": SHAFTS["right shaft"],
    }
    d = RuleReasoner().decide(spot_scene(parts), spot_ctx())
    assert (d.skill, d.object_id) == ("pick", marker_id(spot_scene(parts), "current", "small gear"))
    held = {k: v for k, v in parts.items() if k != "small gear"}
    d = RuleReasoner().decide(spot_scene(held), spot_ctx(holding="small gear"))
    assert d.skill == "place"
    down = {**held, "small gear": SPOTS["table spot A"]}
    d = RuleReasoner().decide(spot_scene(down), spot_ctx())
    # the medium gear blocks the small gear's goal, and its own goal (middle) is free now
    assert (d.skill, d.object_id) == ("pick", marker_id(spot_scene(down), "current", "medium gear"))


def test_an_unfinished_part_without_a_marker_is_not_picked_by_a_key_error():
    """Its insert went onto the middle shaft, its goal is the left one, and the pointer missed it
    this time: no marker to pick it by is a DecisionError (the loop looks again), not a KeyError."""
    from skillpoint.errors import DecisionError
    from skillpoint.reasoning.rule import RuleReasoner
    from skillpoint.types import DecisionContext, HistoryEntry, MarkedScene, Marker

    markers = (
        Marker(1, "current", "left shaft", 100, 100, "location"),
        Marker(2, "current", "middle shaft", 200, 100, "location"),
        Marker(3, "goal", "small gear", 101, 98, "object"),
        Marker(4, "goal", "left shaft", 100, 100, "location"),
        Marker(5, "goal", "middle shaft", 200, 100, "location"),
    )
    image = np.zeros((256, 256, 3), np.uint8)
    scene = MarkedScene({"object": image, "current": image, "goal": image}, markers)
    history = (HistoryEntry(1, "insert", "small gear", "left shaft", "success", "seated", "middle shaft"),)
    context = DecisionContext("", ("small gear",), ("left shaft", "middle shaft"), history=history)
    with pytest.raises(DecisionError, match="no marker on the current image to pick it by"):
        RuleReasoner().decide(scene, context)


def test_each_primitive_declares_how_the_loop_carries_it_out_and_an_incomplete_one_is_refused():
    from skillpoint.primitives import Primitive
    from skillpoint.skills.spec import SKILL_SPECS

    loop = {
        n: (p.loop, p.moves_to, p.locate, p.part, p.judged_target, p.closer_look)
        for n, p in PRIMITIVES.items()
    }
    assert loop == {
        "pick": ("skill", "object", "object", "marked", False, True),
        "place": ("skill", "target", "surface", "held", True, False),
        "insert": ("skill", "target", "object", "held", False, False),
        "done": ("done", None, None, None, False, False),
        "init": ("init", None, None, None, False, False),
    }
    # the executors' constants are the same entries, not a second registry
    assert {n: (s.z_offset_m, s.steps) for n, s in SKILL_SPECS.items()} == {
        n: (p.z_offset_m, p.steps) for n, p in PRIMITIVES.items() if p.loop == "skill"
    }
    with pytest.raises(ValueError, match="a skill names moves_to, locate, part, z_offset_m and steps"):
        Primitive("screw", "screw()", "Turn it.", "unused", "unused", moves_to="object")
    with pytest.raises(ValueError, match="done and init name none of them"):
        Primitive("stop", "stop()", "Stop.", "unused", "unused", loop="done", steps=3)
