"""The rule baseline on gear-3-stacked: the spacer ring goes onto its gear's shaft first.

The goal image hides the spacer under its gear, so the order comes from `DecisionContext.under`.
Each test would fail if the rule inserted (or picked for insertion) the gear before its spacer.
"""

import numpy as np

from skillpoint.perception import mark
from skillpoint.reasoning import RuleReasoner
from skillpoint.types import DecisionContext, HistoryEntry, Point, PointingResult, SceneImages

OBJECTS = ("small gear", "medium gear", "large gear", "spacer ring")
SHAFTS = {"left shaft": (180.0, 140.0), "middle shaft": (256.0, 140.0), "right shaft": (332.0, 140.0)}
SPOTS = {"table spot A": (80.0, 470.0), "table spot B": (440.0, 470.0)}
LOCATIONS = (*SHAFTS, *SPOTS)
GOAL = {"small gear": "left shaft", "medium gear": "middle shaft", "large gear": "right shaft"}
UNDER = (("spacer ring", "medium gear"),)  # the spacer goes under the medium gear, on the middle shaft
TABLE = {
    "small gear": (100.0, 400.0),
    "medium gear": (250.0, 420.0),
    "large gear": (400.0, 400.0),
    "spacer ring": (170.0, 330.0),
}


def scene(current):
    """Parts at pixels on the current image; the goal image shows the gears only (the spacer hidden)."""
    img = np.full((512, 512, 3), 128, np.uint8)
    pts = [Point("object", o, 60.0 + 100 * i, 60.0) for i, o in enumerate(OBJECTS)]
    pts += [Point("current", o, *uv) for o, uv in current.items()]
    pts += [Point("current", s, *uv) for s, uv in {**SHAFTS, **SPOTS}.items()]
    pts += [Point("goal", o, *SHAFTS[s]) for o, s in GOAL.items()]
    pts += [Point("goal", s, *uv) for s, uv in SHAFTS.items()]
    images = SceneImages({"object": img, "current": img, "goal": img})
    return mark(images, PointingResult(points=tuple(pts)), OBJECTS, LOCATIONS)


def ctx(holding=None, history=()):
    return DecisionContext(
        "Assemble.", OBJECTS, LOCATIONS, holding, tuple(history), tuple(SPOTS), under=UNDER
    )


def marker(sc, label):
    return next(m.id for m in sc.in_image("current") if m.label == label)


def inserted(label, shaft):
    return HistoryEntry(len(label), "insert", label, shaft, "success", location=shaft)


def test_the_gear_that_waits_for_its_spacer_is_picked_after_the_spacer():
    # small and large are seated (by our own inserts); medium and the spacer are on the table
    parts = {**TABLE, "small gear": SHAFTS["left shaft"], "large gear": SHAFTS["right shaft"]}
    history = [inserted("small gear", "left shaft"), inserted("large gear", "right shaft")]
    sc = scene(parts)
    d = RuleReasoner().decide(sc, ctx(history=history))
    assert (d.skill, d.object_id) == ("pick", marker(sc, "spacer ring"))
    # holding the spacer: it goes onto the medium gear's goal shaft (the middle one)
    held = {k: v for k, v in parts.items() if k != "spacer ring"}
    sc = scene(held)
    d = RuleReasoner().decide(sc, ctx("spacer ring", history))
    assert (d.skill, d.target_id) == ("insert", marker(sc, "middle shaft"))


def test_a_held_gear_whose_spacer_is_not_on_goes_down_on_a_spot_not_onto_its_shaft():
    sc = scene({k: v for k, v in TABLE.items() if k != "medium gear"})
    d = RuleReasoner().decide(sc, ctx("medium gear"))
    assert (d.skill, d.target_id) == ("place", marker(sc, "table spot A"))
    assert "waits for the spacer ring" in d.rationale
    # once our own insert put the spacer on the middle shaft, the gear goes on top of it
    history = [inserted("spacer ring", "middle shaft")]
    parts = {**{k: v for k, v in TABLE.items() if k != "medium gear"}, "spacer ring": SHAFTS["middle shaft"]}
    sc = scene(parts)
    d = RuleReasoner().decide(sc, ctx("medium gear", history))
    assert (d.skill, d.target_id) == ("insert", marker(sc, "middle shaft"))


def test_a_gear_inserted_before_its_spacer_is_taken_off_again_and_done_waits():
    # every gear seated by our own inserts, the medium one without its spacer (still on the table)
    parts = {**TABLE, **{g: SHAFTS[s] for g, s in GOAL.items()}}
    history = [inserted(g, s) for g, s in GOAL.items()]
    sc = scene(parts)
    d = RuleReasoner().decide(sc, ctx(history=history))
    assert d.skill != "done"
    assert (d.skill, d.object_id) == ("pick", marker(sc, "medium gear"))
    assert "it sits on the middle shaft, the goal of the spacer ring" in d.rationale


def test_done_once_the_spacer_is_under_its_gear_even_though_no_marker_shows_it():
    parts = {g: SHAFTS[s] for g, s in GOAL.items()}  # the spacer is hidden: no current marker
    history = [inserted("spacer ring", "middle shaft"), *(inserted(g, s) for g, s in GOAL.items())]
    d = RuleReasoner().decide(scene(parts), ctx(history=history))
    assert d.skill == "done"
