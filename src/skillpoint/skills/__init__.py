"""Skill execution: Move with the skill's z-offset, then the primitive (scripted or learned).

`SKILL_SPECS` holds, per primitive, the z-offset the robot moves to above the located marker before the
skill starts (the paper's "move to the corresponding location with a z-axis offset") and the fixed
number of control steps the skill runs for. Demonstrations, learned skills and the loop share them.
"""

from skillpoint.skills.spec import SKILL_SPECS, SkillSpec

__all__ = ["SKILL_SPECS", "SkillSpec"]
