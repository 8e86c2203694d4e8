"""Project exceptions: every error a user can cause is one of these, with a message that says what to do."""

from __future__ import annotations

import importlib
from types import ModuleType


class SkillpointError(Exception):
    """Base class for errors caused by input, configuration or an external service (not by a bug)."""


class ConfigError(SkillpointError, ValueError):
    """A configuration value is not allowed; the message lists what is."""


class ModelOutputError(SkillpointError):
    """A model answered something that cannot be used (malformed, empty, out of range)."""


class PointParseError(ModelOutputError):
    """A pointing model's text holds no parseable point in a known format."""


class DecisionError(SkillpointError):
    """A reasoner could not produce a valid decision within its retry budget.

    Attributes:
        attempts: the raw model texts of every attempt, oldest first, so nothing is lost.
        calls: every model call the failed decision made (`skillpoint.types.ModelCall`), so traces and
            benches count its latency and tokens like a successful one's.
    """

    def __init__(self, message: str, attempts: tuple[str, ...] = (), calls: tuple = ()) -> None:
        super().__init__(message)
        self.attempts = attempts
        self.calls = calls


class BackendUnavailableError(SkillpointError):
    """A model server could not be reached or kept failing after bounded retries.

    Attributes:
        calls: the model calls of the same decision that had been answered before the server failed
            (e.g. the invalid replies before a re-ask that found the server gone).
    """

    def __init__(self, message: str, calls: tuple = ()) -> None:
        super().__init__(message)
        self.calls = calls


class MissingExtraError(SkillpointError, ImportError):
    """An optional dependency is not installed; the message names the extra that provides it."""


class WorkspaceError(SkillpointError):
    """A motion target lies outside the robot's workspace; it is refused, never driven to."""


class CheckpointError(SkillpointError):
    """A policy checkpoint is missing, corrupt or does not match the code that loads it."""


class SimulationError(SkillpointError):
    """The simulator went unstable or was given a non-finite action; the episode cannot go on.

    Raised by `skillpoint.sim.env.GearAssemblyEnv.step` for a NaN or Inf in the action or in the state
    after the step, or a MuJoCo warning (bad qpos/qvel/qacc/ctrl, ...) during it. The env must be reset.
    """


class RobotError(SkillpointError):
    """A robot behind a server failed or refused: the message names the robot (its address) and the fault.

    Raised by `skillpoint.remote.RemoteRobot` when the server cannot be reached, stops answering
    within the client's timeout, closes the connection (killed, crashed), restarted under the
    client, speaks another protocol version, or refuses a motion (an emergency stop). The episode
    ends with ``ended_by: "error"``; its trace is kept.
    """


class PolicyError(SkillpointError):
    """A learned policy produced a non-finite action (NaN or Inf); it is never sent to the robot."""


class DatasetError(SkillpointError):
    """A demonstration store is missing, corrupt or inconsistent."""


class ScenePackError(SkillpointError):
    """A scene pack directory (three images + scene.json) is missing a file or has an invalid field."""


class Terminated(KeyboardInterrupt):
    """SIGTERM reached a command (``kill``, ``systemd stop``, ``docker stop``, a CI timeout).

    A `KeyboardInterrupt`, so whatever a command does on Ctrl-C it does on SIGTERM too (a served robot
    is held, the trace, video and report are kept, a bench keeps its finished episodes); the command
    line then exits 143 (128 + SIGTERM) instead of 130.
    """


def interruption(exc: BaseException) -> str:
    """How an interrupted run names its interruption: ``interrupted (Ctrl-C)`` or ``terminated (SIGTERM)``."""
    return "terminated (SIGTERM)" if isinstance(exc, Terminated) else "interrupted (Ctrl-C)"


def import_optional(module: str, extra: str) -> ModuleType:
    """Import an optional dependency, or raise `MissingExtraError` naming the extra to install.

    Args:
        module: the module to import, e.g. ``"openai"``.
        extra: the skillpoint extra that installs it, e.g. ``"vlm"``.
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError(
            f"{module!r} is not installed; install it with: pip install 'skillpoint[{extra}]'"
        ) from exc
