"""How the loop changes its approach when a skill keeps failing on the same part.

A learned skill that failed from one hand-over usually fails again from the same one. So each failed
attempt of a primitive on a part (a pick of the small gear; an insert while holding it) makes the
next attempt of that primitive on that part differ, along `APPROACHES`:

- ``closer``: before the skill, hover above the located point and re-locate the part from the wrist
  camera's close-up depth (`skillpoint.perception.closer`), where the scene camera's few millimetres
  of error are gone;
- ``init_first``: go back to ``init`` first (the gripper opens and goes home, the policy starts
  afresh), then look again;
- ``yaw_deg``: turn the approach about the vertical (the fingers close across the other axis: a part
  against a neighbour or the plate's edge leaves room on one side only);
- ``dz_m``: hand over higher above the target (more room to align before contact).

The attempts of a primitive on a part follow its list, so no two in a row are the same; when the
list is spent the loop refuses that attempt (an invalid decision, shown to the reasoner with the
reason) instead of repeating one. A success on the part starts its lists over. The trace says which
approach each attempt took and why.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Approach:
    """One way of attempting a primitive on a part.

    Attributes:
        name: a short name (the trace's).
        closer: re-locate the part from the wrist camera before the skill.
        init_first: go back to ``init`` before the Move.
        yaw_deg: turn the approach yaw by this much.
        dz_m: hand over this much higher than the skill's z-offset.
    """

    name: str
    closer: bool = False
    init_first: bool = False
    yaw_deg: float = 0.0
    dz_m: float = 0.0

    def describe(self) -> str:
        """What this attempt does differently, in words (empty for the first, plain one)."""
        parts = []
        if self.init_first:
            parts.append("back to init first")
        if self.yaw_deg:
            parts.append(f"approach turned {self.yaw_deg:+.0f} deg")
        if self.dz_m:
            parts.append(f"handed over {self.dz_m * 1000:.0f} mm higher")
        if self.closer:
            parts.append("looked closer with the wrist camera")
        return ", ".join(parts)


APPROACHES: dict[str, tuple[Approach, ...]] = {
    "pick": (
        Approach("as located"),
        Approach("closer", closer=True),
        Approach("init, closer", init_first=True, closer=True),
        Approach("turned, closer", yaw_deg=90.0, closer=True),
    ),
    # holding a part: init would drop it, and the held part hides the wrist camera's view of the shaft
    "insert": (
        Approach("as located"),
        Approach("higher", dz_m=0.01),
        Approach("turned", yaw_deg=30.0),
    ),
    "place": (
        Approach("as located"),
        Approach("higher", dz_m=0.01),
    ),
}
"""Primitive -> its attempts in order (the module docstring)."""


def approach_for(skill: str, failed: int) -> Approach | None:
    """The approach of ``skill``'s next attempt after ``failed`` failed ones in a row; None: spent.

    A primitive without a list (``init``) is always attempted plainly.
    """
    options = APPROACHES.get(skill)
    if options is None:
        return Approach("as located")
    return options[failed] if failed < len(options) else None
