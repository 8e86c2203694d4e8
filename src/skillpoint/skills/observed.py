"""The observed judge: what a skill did, and what the gripper holds, from the robot's own observations.

No simulator: the finger opening after the skill (closed on something, met, or open), the depth image
before and after (each read against the cell's part table by `skillpoint.perception.cellview`) and
the point Move went to. A real cell has all of these.

- **pick**: the fingers must have stopped on something, and a part must have left the map (the held
  part rises with the parked gripper, above what the map keeps). *Which* part is held is the one
  that left, read by its size before the skill (every hub is 9 mm, so the opening alone cannot tell);
  when several left, the one nearest where Move went. A grasp of another part than the one asked for
  is a failed pick that names the part held, and the loop continues from it.
- **insert**: the held part must be released (the fingers open) and seen at a shaft, gone down to the
  base or onto a part the cell stacks under others (a spacer ring, `Cell.stack_levels`); resting on
  the tip (its bottom at the tip's height), or on a gear, is not seated.
- **place**: released, lying flat on the table, within `CellViewConfig.place_tolerance_m` of the table
  spot it was sent to.
- **task status**: every part seen at its goal shaft at its goal level, where the goal is what the goal
  image's depth shows (a photo of the assembled cell), or, without one, where the goal markers point.

Its answers are what the loop decides with; in simulation the benches score with `SimJudge` and
record both judges' answers per skill, so their agreement is measured (`skillpoint.bench.execute`).
"""

from __future__ import annotations

import weakref
from collections.abc import Mapping

import numpy as np

from skillpoint.cell import Cell
from skillpoint.perception.cellview import CellView, CellViewConfig, Sighting, view_cell
from skillpoint.skills.base import Evidence, SkillOutcome
from skillpoint.types import SceneImages


class ObservedJudge:
    """Skill outcomes and task status from the robot's observations (see the module docstring).

    Args:
        cell: the cell's geometry (part table, shafts, spots, gripper range).
        config: the depth map's measurement tolerances.
    """

    name = "observed"

    def __init__(self, cell: Cell, config: CellViewConfig | None = None) -> None:
        self.cell = cell
        self.config = config or CellViewConfig()
        self._views: weakref.WeakKeyDictionary[SceneImages, dict[str, CellView]] = weakref.WeakKeyDictionary()

    # --- what the depth maps show ----------------------------------------------------------------

    def view(self, images: SceneImages, which: str = "current") -> CellView | None:
        """The cell as ``images``' current (or goal) depth shows it, read once per image set."""
        depth = images.depth if which == "current" else images.goal_depth
        if depth is None or images.camera is None:
            return None
        views = self._views.setdefault(images, {})
        if which not in views:
            frames = images.depth_frames if which == "current" else images.goal_depth_frames
            views[which] = view_cell(depth, images.camera, self.cell, self.config, frames=frames)
        return views[which]

    def closed(self, opening_m: float) -> bool:
        """The fingers stopped on something (neither met nor open)."""
        lo, hi = self.cell.holding_opening_m
        return lo < opening_m < hi

    def _seated(self, s: Sighting | None) -> bool:
        """Gone down its shaft: on the base, or on a part the cell stacks under others (a spacer ring).

        A part on a part that goes under nothing (a gear on a gear) rests on it, as `SimJudge` reads it.
        """
        if s is None or s.shaft is None or s.part is None:
            return False
        return s.level == "down" or (s.level.startswith("on:") and s.level[3:] in self.cell.stack_levels)

    def _at_goal_level(self, s: Sighting | None) -> bool:
        """Seated with its bottom at its goal level: the base plus every part the cell stacks under it."""
        if not self._seated(s) or s is None or s.bottom_z is None or s.part is None:
            return False
        return abs(s.bottom_z - self.cell.goal_level_z(s.part)) <= self.cell.level_tolerance_m

    # --- the judge -------------------------------------------------------------------------------

    def skill_outcome(
        self,
        skill: str,
        intended: str | None,
        held_before: str | None,
        target: str | None,
        evidence: Evidence,
    ) -> SkillOutcome:
        """What ``skill`` did (meant for ``intended``, at ``target``, holding ``held_before``)."""
        before, after = self.view(evidence.before), self.view(evidence.after)
        if before is None or after is None:
            return SkillOutcome(False, "no depth image to judge the skill by", held_before)
        closed = self.closed(evidence.opening_m)
        if skill == "pick":
            return self._pick(intended, before, after, closed, evidence.target)
        if held_before is None:
            return SkillOutcome(False, f"{skill} started with nothing in the gripper", None)
        if closed:
            return SkillOutcome(False, f"the {held_before} is still in the gripper", held_before)
        seen = after.where(held_before)
        if skill == "insert":
            return self._insert(held_before, seen)
        if skill == "place":
            return self._place(held_before, seen, target)
        raise ValueError(f"no outcome check for skill {skill!r}")

    def _pick(
        self, intended: str | None, before: CellView, after: CellView, closed: bool, target: np.ndarray | None
    ) -> SkillOutcome:
        if not closed:
            return SkillOutcome(False, "the gripper closed on nothing: no part is held", None)
        gone = sorted(before.parts() - after.parts())
        if len(gone) > 1 and target is not None:  # the one nearest where Move went
            gone.sort(key=lambda p: min(np.hypot(*(np.asarray(s.xy) - target[:2])) for s in before.of(p)))
        if not gone:
            return SkillOutcome(
                False,
                "the fingers closed on something, but no part left where it was: nothing known held",
                None,
                certain=False,
            )
        held = gone[0]
        if intended is not None and held != intended:
            return SkillOutcome(
                False, f"grasped the {held} instead of the {intended}: the {held} is held", held
            )
        return SkillOutcome(True, f"holding the {held}", held)

    def _insert(self, part: str, seen: Sighting | None) -> SkillOutcome:
        if seen is None:
            return SkillOutcome(
                False, f"the {part} is not seen on the cell after the insert", None, certain=False
            )
        if seen.shaft is None:
            return SkillOutcome(False, f"the {part} is not on a shaft", None)
        if self._seated(seen):
            return SkillOutcome(True, f"the {part} is seated on the {seen.shaft}", None, seen.shaft)
        if seen.level == "tip":
            return SkillOutcome(
                False, f"the {part} rests on the {seen.shaft} but is not seated", None, seen.shaft
            )
        return SkillOutcome(
            False,
            f"the {part} is on the {seen.shaft} but not at its level",
            None,
            seen.shaft,
            certain=seen.level != "unknown",
        )

    def _place(self, part: str, seen: Sighting | None, target: str | None) -> SkillOutcome:
        if seen is None:
            return SkillOutcome(
                False, f"the {part} is not seen on the cell after the place", None, certain=False
            )
        if seen.shaft is not None:
            return SkillOutcome(
                False, f"the {part} went onto the {seen.shaft}, not the table", None, seen.shaft
            )
        if seen.level != "flat":
            return SkillOutcome(
                False,
                f"the {part} was released but is not lying flat on the table",
                None,
                certain=seen.level != "unknown",
            )
        spot = self.cell.spots.get(target) if target is not None else None
        if spot is not None:
            off = float(np.hypot(seen.xy[0] - spot[0], seen.xy[1] - spot[1]))
            if off > self.config.place_tolerance_m:
                return SkillOutcome(
                    False, f"the {part} was put down {off * 100:.0f} cm from the {target}", None
                )
        return SkillOutcome(True, f"the {part} was put down" + (f" on the {target}" if target else ""), None)

    # --- the task --------------------------------------------------------------------------------

    def goal(self, images: SceneImages, markers: Mapping[str, str] | None = None) -> dict[str, str]:
        """Part label -> its goal shaft: from the goal image's depth, else the goal markers' shafts."""
        view = self.view(images, "goal")
        if view is not None:
            return {s.part: s.shaft for s in view if s.part is not None and s.shaft is not None}
        return dict(markers or {})

    def task_status(
        self, images: SceneImages, markers: Mapping[str, str] | None = None
    ) -> tuple[bool, dict[str, bool]]:
        """(every part seated at its goal shaft and level, part label -> whether it is), as observed."""
        view = self.view(images)
        goal = self.goal(images, markers)
        if view is None or not goal:
            return False, {}
        status = {}
        for part in self.cell.parts:
            s = view.where(part)
            status[part] = s is not None and s.shaft == goal.get(part) and self._at_goal_level(s)
        stray = any(s.part is not None and s.shaft is not None and goal.get(s.part) != s.shaft for s in view)
        return all(status.values()) and not stray, status

    def explain(self, images: SceneImages, markers: Mapping[str, str] | None = None) -> str:
        """Why the task is not assembled as observed (for a refused ``done``), or '' when it is."""
        ok, status = self.task_status(images, markers)
        if ok:
            return ""
        view, goal = self.view(images), self.goal(images, markers)
        if view is None:
            return "the current image has no depth to check the assembly by"
        if not goal:
            return "the goal is unknown (no goal depth and no goal markers)"
        missing = []
        for part, done in status.items():
            if done:
                continue
            s = view.where(part)
            where = s.describe() if s is not None else f"the {part} is not seen"
            missing.append(f"{where} (goal: the {goal.get(part, 'unknown shaft')})")
        return "; ".join(missing) or "a part is on a shaft that is not its goal"
