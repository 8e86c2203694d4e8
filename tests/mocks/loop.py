"""Loop stand-ins: a reasoner that answers from a script, a pick that does nothing."""

from skillpoint.skills.base import SkillRun
from skillpoint.types import Decision


class ScriptedReasoner:
    """Answers from a list of (skill, object label, target label); records every context it saw."""

    def __init__(self, answers):
        self.answers = list(answers)
        self.contexts = []

    def decide(self, scene, context):
        self.contexts.append(context)
        answer = self.answers.pop(0) if self.answers else ("done", None, None)
        if isinstance(answer, Exception):
            raise answer
        skill, obj, tgt = answer
        current = scene.in_image("current")
        oid = next(m.id for m in current if m.label == obj) if obj else None
        tid = next(m.id for m in current if m.label == tgt) if tgt else None
        return Decision(skill, oid, tid, rationale="scripted test answer")


class FailingSkill:
    """A pick that does nothing: the simulator's check finds the gripper empty."""

    name = "pick"

    def __init__(self):
        self.calls = 0

    def run(self, env, on_step=None):
        self.calls += 1
        return SkillRun(0)
