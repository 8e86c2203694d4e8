"""Per-primitive execution constants shared by collection, learned skills and the loop.

A view of the executable primitives' entries in `skillpoint.primitives.PRIMITIVES`, where they are
declared.
"""

from __future__ import annotations

from dataclasses import dataclass

from skillpoint.primitives import PRIMITIVES


@dataclass(frozen=True)
class SkillSpec:
    """How one primitive is executed.

    Attributes:
        name: the primitive.
        z_offset_m: ``Primitive.z_offset_m``.
        steps: ``Primitive.steps``.
    """

    name: str
    z_offset_m: float
    steps: int

    def __post_init__(self) -> None:
        if not 0.0 <= self.z_offset_m <= 0.2:
            raise ValueError(f"{self.name}: z_offset_m must be in [0, 0.2] m, got {self.z_offset_m}")
        if not 1 <= self.steps <= 1000:
            raise ValueError(f"{self.name}: steps must be in [1, 1000], got {self.steps}")


SKILL_SPECS: dict[str, SkillSpec] = {
    name: SkillSpec(name, z_offset_m=p.z_offset_m, steps=p.steps)  # type: ignore[arg-type]
    for name, p in PRIMITIVES.items()
    if p.loop == "skill"
}
"""The primitives that move to a marker and run a (learned or scripted) policy, from their
`skillpoint.primitives.PRIMITIVES` entries (the one registry)."""


def get_skill_spec(name: str) -> SkillSpec:
    """Look up a skill spec; the error lists the primitives that have one."""
    try:
        return SKILL_SPECS[name]
    except KeyError:
        raise KeyError(f"no executable skill {name!r}; valid: {', '.join(SKILL_SPECS)}") from None
