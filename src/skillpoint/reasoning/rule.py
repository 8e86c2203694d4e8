"""The ``rule`` reasoner: a geometric baseline with no VLM, deciding from the marker table alone.

It is built to stay right when Stage 1 points like a real VLM: several pixels off, anywhere on a part,
or not at all. So it never compares two noisy pixels against a pixel tolerance. It asks which shaft
each part is at, and which shaft its goal is, by matching markers to location markers *jointly*
(one part per shaft, a minimum-cost assignment), which a few pixels of error cannot flip; and for
whether a part is finished it trusts the history of its own inserts over the 2-D picture:

- goal: the goal image's part markers are matched to its location markers (the shafts);
- where: the current image's part markers are matched to its location markers, each part also free
  to be "on the table" at a cost of `RuleConfig.table_frac` of the shaft spacing;
- finished: a part our own insert seated is where that insert's outcome check says it went (the shaft
  it is on, even when the marker it was sent to was mislabelled); it is finished when that is its
  goal shaft, unless its marker is now clearly far from there (knocked off). A part whose latest
  insert failed is not finished, however seated it looks in 2-D (a gear resting on a shaft tip). A
  part with no insert in the history is finished when it is matched to its goal shaft.

Order dependencies (`DecisionContext.under`: a spacer ring goes onto its gear's shaft first, and the
goal image hides it): the lower part's goal is the upper part's goal shaft; the upper part is not
finished while the lower one is not, and a lower part under its upper one counts as nobody's block. A
lower part with no marker and no history, whose upper part sits on its goal, is taken to be hidden
under it (finished).

Then:

1. Holding a part: insert (or place) it at its goal shaft's location marker on the current image;
   put it down on a free table spot first while its goal is taken, or while a part that goes under
   it is not finished.
2. Gripper empty, every part finished: ``done``.
3. Otherwise pick an unfinished part that has a marker on the current image: first one that sits on
   another part's goal shaft (it blocks that part), then one that waits for no part under it, else
   the first in the task's order.

It cannot judge what it cannot see: no goal for a held part, no unfinished part it can see while
some part's state is unknown, are `DecisionError`s (the loop looks again). Every rationale starts
with ``[rule baseline]``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from skillpoint.errors import ConfigError, DecisionError
from skillpoint.types import Decision, DecisionContext, HistoryEntry, MarkedScene, Marker

TAG = "[rule baseline]"
TABLE = "the table"


@dataclass(frozen=True)
class RuleConfig:
    """Settings of the rule baseline.

    Attributes:
        table_frac: a part is matched to "the table" instead of a shaft when that is cheaper than this
            fraction of the spacing between shaft markers (0.75: a gear seated on a shaft is at most a
            gear radius plus the pointing error from it; a gear on the table is more than a spacing
            away).
        knocked_frac: a part whose latest insert succeeded counts as knocked off when its current
            marker is farther than this fraction of the spacing from that shaft.
        held_skill: what to do with a held part (``insert`` for parts that go onto shafts).
    """

    table_frac: float = 0.75
    knocked_frac: float = 1.2
    held_skill: Literal["insert", "place"] = "insert"

    def __post_init__(self) -> None:
        if not 0.0 < self.table_frac < self.knocked_frac:
            raise ConfigError(
                f"need 0 < table_frac < knocked_frac, got {self.table_frac} and {self.knocked_frac}"
            )
        if self.held_skill not in ("insert", "place"):
            raise ConfigError(f"held_skill must be insert|place, got {self.held_skill!r}")


def _dist(a: Marker, b: Marker) -> float:
    return math.hypot(a.u - b.u, a.v - b.v)


def _first_by_label(markers: tuple[Marker, ...], kind: str) -> dict[str, Marker]:
    table: dict[str, Marker] = {}
    for m in markers:
        if m.kind == kind:
            table.setdefault(m.label, m)
    return table


def _spacing(places: dict[str, Marker], scene: MarkedScene) -> float:
    """The median distance between neighbouring location markers (the shaft spacing, px).

    With fewer than two markers, a tenth of the image width.
    """
    points = sorted((m.u, m.v) for m in places.values())
    gaps = [math.dist(a, b) for a, b in itertools.pairwise(points)]
    return float(np.median(gaps)) if gaps else scene.images["current"].shape[1] / 10


def match(
    parts: dict[str, Marker], places: dict[str, Marker], table_cost: float | None = None
) -> dict[str, str]:
    """Each part's location label by a joint minimum-cost assignment (one part per location).

    Args:
        parts: part label -> its marker.
        places: location label -> its marker (same image).
        table_cost: with a value, every part may instead be matched to `TABLE` at this cost.

    Returns:
        part label -> location label (or `TABLE`).
    """
    from scipy.optimize import linear_sum_assignment

    part_names, place_names = list(parts), list(places)
    if not part_names:
        return {}
    cost = np.array([[_dist(parts[p], places[q]) for q in place_names] for p in part_names]).reshape(
        len(part_names), len(place_names)
    )  # (P, L)
    columns = list(place_names)
    if table_cost is not None:
        cost = np.concatenate([cost, np.full((len(part_names), len(part_names)), table_cost)], axis=1)
        columns += [TABLE] * len(part_names)
    if cost.shape[1] < cost.shape[0]:  # more parts than places and no table: the nearest ones win
        cost = np.concatenate([cost, np.full((len(part_names), cost.shape[0] - cost.shape[1]), 1e9)], axis=1)
        columns += [TABLE] * (len(part_names) - len(columns))
    rows, cols = linear_sum_assignment(cost)
    return {part_names[r]: columns[c] for r, c in zip(rows, cols, strict=True)}


def _last_put(history: Sequence[HistoryEntry]) -> dict[str, HistoryEntry]:
    """Each part's most recent insert or place in the history."""
    last: dict[str, HistoryEntry] = {}
    for entry in history:
        if entry.skill in ("insert", "place") and entry.object_label is not None:
            last[entry.object_label] = entry
    return last


@dataclass(frozen=True)
class _Reading:
    """One reading of the scene: what the three rules decide from, built once per decision (`_read`).

    Attributes:
        parts: the task's parts, in its order.
        current: part label -> its marker on the current image.
        places: fixture (shaft) label -> its marker on the current image.
        spots: table spot label -> its marker on the current image.
        seen: the parts with a marker on the current image, the held one left out.
        spacing: the shaft spacing on the current image, px.
        goal_of: part -> its goal shaft (parts whose goal cannot be told are left out).
        where: seen part -> the shaft it is at, or `TABLE`.
        state: part -> ``finished``, ``unknown``, or why it is not finished.
        taken: shaft -> the part that takes it now (finished on it, or sitting on it).
        below: upper part -> the part that goes under it first.
    """

    parts: list[str]
    current: dict[str, Marker]
    places: dict[str, Marker]
    spots: dict[str, Marker]
    seen: dict[str, Marker]
    spacing: float
    goal_of: dict[str, str]
    where: dict[str, str]
    state: dict[str, str]
    taken: dict[str, str]
    below: dict[str, str]

    def taken_by_other(self, part: str) -> bool:
        """Whether another part takes ``part``'s goal shaft (a part under it on that shaft does not)."""
        return self.taken.get(self.goal_of.get(part, ""), part) not in (part, self.below.get(part))

    def waits(self, part: str) -> bool:
        """Whether a part that goes under ``part`` is not finished yet."""
        return part in self.below and self.state.get(self.below[part]) != "finished"

    def blocking(self, part: str) -> str | None:
        """The part whose goal shaft ``part`` sits on, or None."""
        return next(
            (p for p in self.parts if p != part and self.goal_of.get(p) == self.where.get(part)), None
        )


def _read(scene: MarkedScene, context: DecisionContext, config: RuleConfig) -> _Reading:
    """Read the scene once, in the module docstring's order: goal, where, finished, order dependencies.

    Raises:
        DecisionError: no location marker on the current image, or no part marker on the goal image.
    """
    spot_names = set(context.spots)
    current = _first_by_label(scene.in_image("current"), "object")
    goal = _first_by_label(scene.in_image("goal"), "object")
    located = _first_by_label(scene.in_image("current"), "location")
    places = {k: m for k, m in located.items() if k not in spot_names}  # the fixtures
    spots = {k: m for k, m in located.items() if k in spot_names}
    goal_located = _first_by_label(scene.in_image("goal"), "location")
    goal_places = {**places, **{k: m for k, m in goal_located.items() if k not in spot_names}}
    if not places:
        raise DecisionError(f"{TAG} the current image has no location marker to act at")
    parts = list(context.objects)
    if not any(o in goal for o in parts):
        raise DecisionError(f"{TAG} no part has a marker on the goal image; nothing to compare")
    under = dict(context.under)  # lower part -> the part on top of it
    last = _last_put(context.history)

    # goal: the goal image's parts matched to its shafts
    goal_of = match({o: goal[o] for o in parts if o in goal and o not in under}, goal_places)
    for o in parts:  # a goal the pointer missed this time: where our own insert of it was aimed
        put = last.get(o)
        aimed = put is not None and put.outcome == "success" and put.location == put.target_label
        if o not in goal_of and aimed and put is not None and put.location:
            goal_of[o] = put.location
    for lower, upper in under.items():  # a hidden lower part's goal: its upper part's shaft
        if upper in goal_of:
            goal_of[lower] = goal_of[upper]

    # where: the current image's parts matched to its shafts, or to the table
    spacing = _spacing(places, scene)
    seen = {o: current[o] for o in parts if o in current and o != context.holding}
    where = match(seen, places, table_cost=config.table_frac * spacing)

    # finished: our own inserts first, then the picture
    far = config.knocked_frac * spacing
    state = {o: _state(last.get(o), seen.get(o), where.get(o), goal_of.get(o), places, far) for o in parts}

    # order dependencies: a part that goes under another
    for lower, upper in under.items():
        hidden = lower not in current and lower not in last and where.get(upper) == goal_of.get(upper)
        if state.get(lower) == "unknown" and hidden and upper in seen:
            # no marker anywhere and nothing in the history: it can only be under its upper part,
            # which sits on its goal (a single frame, e.g. a scene pack, has no history to say so)
            state[lower] = "finished"
        if state.get(upper) == "finished" and state.get(lower) != "finished":
            state[upper] = f"the {lower} must go under it first"

    # what each shaft is taken by now (a part finished on it, or one sitting on it)
    taken = {where[o]: o for o in seen if where[o] != TABLE}
    taken.update({goal_of[o]: o for o in parts if state[o] == "finished" and o in goal_of})
    below = {upper: lower for lower, upper in under.items()}
    return _Reading(parts, current, places, spots, seen, spacing, goal_of, where, state, taken, below)


def _state(
    put: HistoryEntry | None,
    marker: Marker | None,
    at: str | None,
    goal: str | None,
    places: dict[str, Marker],
    far_px: float,
) -> str:
    """One part's state: ``finished``, ``unknown``, or why it is not finished.

    Args:
        put: its latest insert or place in the history.
        marker: its marker on the current image (None: not seen, or held).
        at: where it is matched to (a shaft or `TABLE`; None when not seen).
        goal: its goal shaft (None: cannot be told).
        places: the shafts' markers on the current image.
        far_px: a seated part's marker farther than this from its shaft was knocked off.
    """
    if put is not None and put.outcome == "success" and put.skill == "insert" and put.location:
        # Where our own insert left it, as its outcome check saw it; the markers only say
        # whether it has been knocked off since.
        on = put.location
        if marker is not None and on in places and _dist(marker, places[on]) > far_px:
            return f"its marker is far from the {on} it was seated on (knocked off?)"
        if goal is None:
            return "unknown"
        if on != goal:
            return f"it went onto the {on}; its goal is the {goal}"
        return "finished"
    if put is not None and put.outcome == "failed":
        return (
            f"its last {put.skill} failed ({put.note or 'not seated'})" if marker is not None else "unknown"
        )
    if marker is None or goal is None:
        return "unknown"
    if at == goal:
        return "finished"
    if at == TABLE:
        return "it is on the table"
    return f"it is at the {at}, its goal is the {goal}"


class RuleReasoner:
    """Stage 2 without a model (see the module docstring).

    Args:
        config: matching settings and the skill for held parts.
    """

    name = "rule"

    def __init__(self, config: RuleConfig | None = None) -> None:
        self.config = config or RuleConfig()

    def decide(self, scene: MarkedScene, context: DecisionContext) -> Decision:
        """Choose the next skill from the marker table (see `skillpoint.reasoning.Reasoner`).

        Raises:
            DecisionError: the markers do not allow a decision (a needed marker is missing).
        """
        r = _read(scene, context, self.config)

        # 1. Holding a part: insert (or place) it at its goal shaft; put it down first while blocked.
        if context.holding is not None:
            held = context.holding
            blocked = None
            if r.taken_by_other(held):
                blocked = f"is taken by the {r.taken[r.goal_of[held]]}"
            elif r.waits(held):
                blocked = f"waits for the {r.below[held]}, which goes on first"
            return self._put(r, held, blocked)

        # 2. Gripper empty, every part finished: done.
        pending = [o for o in r.parts if r.state[o] not in ("finished", "unknown")]
        if not pending:
            unknown = [o for o in r.parts if r.state[o] == "unknown"]
            if unknown:
                raise DecisionError(
                    f"{TAG} cannot tell whether the {', '.join(unknown)} is finished: its marker is missing "
                    "on the current or the goal image"
                )
            return Decision(
                skill="done",
                object_id=None,
                target_id=None,
                rationale=f"{TAG} every part is on its goal shaft (and no insert of it failed since): done.",
            )

        # 3. Pick an unfinished part with a marker: first one that sits on another part's goal shaft
        # (it blocks that part), then one that waits for no part under it, then one whose own goal is
        # free (it goes straight home), then the task's order.
        visible = [o for o in pending if o in r.current]
        if not visible:  # e.g. a part whose insert went onto another shaft, with no marker this time
            raise DecisionError(
                f"{TAG} the {', '.join(pending)} is not finished but has no marker on the current image "
                "to pick it by"
            )
        choice = min(
            visible,
            key=lambda o: (r.blocking(o) is None, r.waits(o), r.taken_by_other(o), r.parts.index(o)),
        )
        blocker = r.blocking(choice)
        why = (
            f"it sits on the {r.where[choice]}, the goal of the {blocker}"
            if blocker is not None
            else r.state[choice]
        )
        marker = r.current[choice]
        return Decision(
            skill="pick",
            object_id=marker.id,
            target_id=None,
            rationale=f"{TAG} the {choice} [{marker.id}] is not finished ({why}): pick it.",
        )

    def _put(self, r: _Reading, held: str, blocked: str | None) -> Decision:
        """Holding ``held``: insert it on its goal shaft, or put it down on a free spot while blocked.

        ``blocked`` says why it cannot go on yet (its goal is taken, or a part that goes under it is not
        finished); None: it can.
        """
        cfg = self.config
        shaft = r.goal_of.get(held)
        if shaft is None or shaft not in r.places:
            raise DecisionError(
                f"{TAG} holding the {held}, but its goal "
                + ("has no marker on the goal image" if shaft is None else f"{shaft} has no marker now")
            )
        part = r.current.get(held)
        object_id = part.id if part is not None else None
        if blocked is not None and r.spots:
            free = [
                k
                for k, m in r.spots.items()
                if all(_dist(m, p) > cfg.table_frac * r.spacing for p in r.seen.values())
            ]
            if free:
                spot = r.spots[free[0]]
                return Decision(
                    skill="place",
                    object_id=object_id,
                    target_id=spot.id,
                    rationale=(
                        f"{TAG} holding the {held}; its goal, the {shaft}, {blocked}: put it down on the "
                        f"free {spot.label} [{spot.id}] first."
                    ),
                )
        return Decision(
            skill=cfg.held_skill,
            object_id=object_id,
            target_id=r.places[shaft].id,
            rationale=(
                f"{TAG} holding the {held}; on the goal image it sits on the {shaft}: "
                f"{cfg.held_skill} it at [{r.places[shaft].id}]."
            ),
        )
