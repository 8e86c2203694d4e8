"""Per-primitive execution constants shared by collection, learned skills and the loop."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SkillSpec:
    """How one primitive is executed.

    Attributes:
        name: the primitive.
        z_offset_m: the tool centre point is moved this far above the located marker point before the
            skill starts (pick: above the gear's hub top; insert: above the shaft tip, which leaves the
            held gear's bore ~3.5 cm above it; place: above the surface point).
        steps: control steps the skill runs for after the Move (demonstrations are padded to it by
            holding still). The expert needs about half of it (pick ~17, insert ~18 steps at 10 Hz);
            the rest is slack for a learned policy that is slower to converge.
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
    "pick": SkillSpec("pick", z_offset_m=0.05, steps=32),
    "place": SkillSpec("place", z_offset_m=0.06, steps=32),
    "insert": SkillSpec("insert", z_offset_m=0.05, steps=40),
}
"""The primitives that move to a marker and run a (learned or scripted) policy."""


def get_skill_spec(name: str) -> SkillSpec:
    """Look up a skill spec; the error lists the primitives that have one."""
    try:
        return SKILL_SPECS[name]
    except KeyError:
        raise KeyError(f"no executable skill {name!r}; valid: {', '.join(SKILL_SPECS)}") from None
