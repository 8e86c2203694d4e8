"""Skill execution: Move with the skill's z-offset, then the primitive (scripted or learned).

`SKILL_SPECS` holds, per primitive, the z-offset the robot moves to above the located marker before the
skill starts (the paper's "move to the corresponding location with a z-axis offset") and the fixed
number of control steps the skill runs for. Demonstrations, learned skills and the loop share them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from skillpoint.errors import ConfigError
from skillpoint.skills.spec import SKILL_SPECS, SkillSpec

if TYPE_CHECKING:
    from skillpoint.skills.base import Skill

SKILL_KINDS = ("scripted", "learned")


def load_skills(spec: str) -> dict[str, Skill]:
    """Executors for pick, place and insert from a command-line spec.

    Args:
        spec: ``scripted`` (the expert acting locally, an upper bound) or ``learned:DIR`` (one
            Diffusion Policy checkpoint per primitive in ``DIR/pick``, ``DIR/insert`` and, optionally,
            ``DIR/place``).

    Raises:
        ConfigError: an unknown spec.
        CheckpointError: a learned checkpoint is missing.
    """
    kind, _, root = spec.partition(":")
    if kind == "scripted" and not root:
        from skillpoint.skills.scripted import ScriptedSkill

        return {name: ScriptedSkill(name) for name in SKILL_SPECS}
    if kind == "learned" and root:
        from pathlib import Path

        from skillpoint.skills.learned import learned_skills

        names = ("pick", "insert") + (("place",) if (Path(root) / "place" / "config.json").is_file() else ())
        return dict(learned_skills(root, names=names))
    raise ConfigError(
        f"skills must be 'scripted' or 'learned:DIR' (checkpoints in DIR/<skill>), got {spec!r}"
    )


__all__ = ["SKILL_KINDS", "SKILL_SPECS", "SkillSpec", "load_skills"]
