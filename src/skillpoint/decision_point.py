"""What happens at a decision point: Stage 1, the identity check, the markers, then Stage 2.

The loop (`skillpoint.agent.AssemblyAgent`) and a decision on a scene pack (`skillpoint.decide`,
which ``skillpoint decide`` runs once and ``bench select`` per trial) both go through `perceive` and
`decide`, so Experiment 1 scores the Stage 1 the loop runs, the identity check included:

1. the pointer names every object and location on the three images (Stage 1);
2. every point on an image with depth is checked against the object it lands on
   (`skillpoint.perception.identity`: a point on another part is moved to the named one, or
   dropped), when there is a `IdentityChecker` (a cell and depth);
3. the checked points become numbered markers (`skillpoint.perception.mark`);
4. the reasoner reads the marked images and answers (Stage 2).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from skillpoint.cell import Cell
from skillpoint.perception import mark
from skillpoint.perception.identity import IdentityCheck, check_identity
from skillpoint.perception.pointing import Pointer
from skillpoint.reasoning import Reasoner
from skillpoint.skills.observed import ObservedJudge
from skillpoint.types import Decision, DecisionContext, MarkedScene, PointingResult, SceneImages

Timer = Callable[[str], contextlib.AbstractContextManager[None]]
"""``timed(stage)``: a context manager that adds the block's wall time to ``stage``."""


@contextlib.contextmanager
def untimed(_stage: str) -> Iterator[None]:
    """A `Timer` that records nothing."""
    yield


def timing_into(timings: dict[str, float]) -> Timer:
    """A `Timer` that adds each block's wall time (seconds) to ``timings[stage]``."""

    @contextlib.contextmanager
    def timed(stage: str) -> Iterator[None]:
        t = time.perf_counter()
        try:
            yield
        finally:
            timings[stage] = timings.get(stage, 0.0) + time.perf_counter() - t

    return timed


@dataclass(frozen=True, eq=False)
class Perceived:
    """Stage 1 and its markers.

    Attributes:
        pointed: what the pointer returned.
        points: the points after the identity check (``pointed`` when nothing was checked).
        identity: what the identity check moved or dropped (empty when nothing was checked).
        scene: the marked images the reasoner reads.
    """

    pointed: PointingResult
    points: PointingResult
    identity: tuple[IdentityCheck, ...]
    scene: MarkedScene


class IdentityChecker:
    """Checks Stage-1 points against what the images' depth shows of ``cell``.

    Args:
        cell: the cell's parts, shafts and spots.
        observer: reads the depth images (its views are cached per image set, so a judge that
            shares it reads each depth image once); default, an `ObservedJudge` of ``cell``.
    """

    def __init__(self, cell: Cell, observer: ObservedJudge | None = None) -> None:
        self.cell = cell
        self.observer = observer or ObservedJudge(cell)

    def __call__(
        self, images: SceneImages, points: PointingResult
    ) -> tuple[PointingResult, tuple[IdentityCheck, ...]]:
        """The checked points and the checks; ``points`` unchanged when no image has depth."""
        views = {}
        for which in ("current", "goal"):
            view = self.observer.view(images, which)
            if view is not None:
                views[which] = view
        if not views or images.camera is None:
            return points, ()
        return check_identity(points, views, images.camera, self.cell)


def perceive(
    images: SceneImages,
    context: DecisionContext,
    pointer: Pointer,
    checker: IdentityChecker | None = None,
    timed: Timer = untimed,
) -> Perceived:
    """Stage 1 on ``images``, the identity check (with a ``checker``), and the markers.

    ``timed`` gets the stages ``pointing``, ``identity`` (only with a checker) and ``marking``.

    Raises:
        BackendUnavailableError: the pointer's model server could not be reached or kept failing.
    """
    with timed("pointing"):
        pointed = pointer.point(images, context.objects, context.locations)
    points, identity = pointed, ()
    if checker is not None:
        with timed("identity"):
            points, identity = checker(images, pointed)
    with timed("marking"):
        scene = mark(images, points, context.objects, context.locations)
    return Perceived(pointed, points, tuple(identity), scene)


def decide(
    scene: MarkedScene, context: DecisionContext, reasoner: Reasoner, timed: Timer = untimed
) -> Decision:
    """Stage 2: the reasoner's decision on the marked ``scene`` (timed as ``reasoning``).

    Raises:
        DecisionError: the reasoner gave no valid decision (its attempts are on the error).
        BackendUnavailableError: its model server could not be reached or kept failing.
    """
    with timed("reasoning"):
        return reasoner.decide(scene, context)
