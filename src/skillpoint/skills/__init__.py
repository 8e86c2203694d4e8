"""Skill execution: Move with the skill's z-offset, then the primitive (scripted or learned).

`SKILL_SPECS` holds, per primitive, the z-offset the robot moves to above the located marker before the
skill starts (the paper's "move to the corresponding location with a z-axis offset") and the fixed
number of control steps the skill runs for. Demonstrations, learned skills and the loop share them.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from skillpoint.errors import ConfigError
from skillpoint.skills.spec import SKILL_SPECS, SkillSpec

if TYPE_CHECKING:
    from skillpoint.skills.base import Skill


def parse_skills_spec(spec: str) -> tuple[str, Path | None]:
    """``scripted`` -> ("scripted", None); ``learned:DIR`` -> ("learned", DIR).

    Raises:
        ConfigError: anything else.
    """
    kind, _, root = spec.partition(":")
    if kind == "scripted" and not root:
        return "scripted", None
    if kind == "learned" and root:
        return "learned", Path(root)
    raise ConfigError(
        f"skills must be 'scripted' or 'learned:DIR' (checkpoints in DIR/<skill>), got {spec!r}"
    )


def skills_image_size(spec: str) -> int:
    """The policy-camera size the skills need: a learned checkpoint fixes it; scripted skills use 96.

    Raises:
        ConfigError: a bad spec.
        CheckpointError: the ``pick`` checkpoint is missing or unreadable.
    """
    _, root = parse_skills_spec(spec)
    if root is None:
        return 96
    from skillpoint.errors import CheckpointError
    from skillpoint.policy.view import checkpoint_image_size

    sizes = {
        name: checkpoint_image_size(root / name)
        for name in SKILL_SPECS
        if (root / name / "config.json").is_file()
    }
    if not sizes:
        return checkpoint_image_size(root / "pick")  # names what is missing
    if len(set(sizes.values())) > 1:
        raise CheckpointError(
            f"the checkpoints in {root} were trained at different camera sizes ({sizes}); one robot has "
            "one camera size: retrain them at one --image-size"
        )
    return next(iter(sizes.values()))


def skills_read_cameras(spec: str) -> bool:
    """Whether the skills of ``spec`` read the policy cameras: learned ones do, the scripted expert not.

    A robot that runs scripted skills renders no policy cameras (``EnvConfig.render_policy_cameras``):
    on the simulated cell a control step then takes ~9 ms instead of ~48 ms (docs/PERFORMANCE.md).

    Raises:
        ConfigError: a bad spec.
    """
    kind, _ = parse_skills_spec(spec)
    return kind != "scripted"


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
    _, root = parse_skills_spec(spec)
    if root is None:
        from skillpoint.skills.scripted import ScriptedSkill

        return {name: ScriptedSkill(name) for name in SKILL_SPECS}
    from skillpoint.skills.learned import learned_skills

    names = ("pick", "insert") + (("place",) if (root / "place" / "config.json").is_file() else ())
    return dict(learned_skills(root, names=names))


__all__ = ["SKILL_SPECS", "SkillSpec", "load_skills", "parse_skills_spec", "skills_image_size"]
