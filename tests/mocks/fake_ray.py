"""A stand-in for the ``ray`` module (an optional extra): enough of its API for `skillpoint.parallel`.

Tasks run at once, in this process, when submitted; ``init`` records the address it was given and
can be told to fail as an unreachable cluster does.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


class _Ref:
    """An object ref: the task's result, already computed."""

    def __init__(self, result: Any) -> None:
        self.result = result


class _RemoteFunction:
    def __init__(self, fn: Callable[..., Any]) -> None:
        self.fn = fn

    def remote(self, *args: Any) -> _Ref:
        return _Ref(self.fn(*args))


class FakeRay:
    """``sys.modules["ray"] = FakeRay()``.

    Args:
        init_error: raised by ``init`` (e.g. ``ConnectionError``, as ray raises for a cluster it
            cannot reach), or None.

    Attributes:
        addresses: the address of every ``init`` call.
        tasks: how many tasks were submitted.
    """

    def __init__(self, init_error: Exception | None = None) -> None:
        self.init_error = init_error
        self.addresses: list[str | None] = []
        self.tasks = 0
        self._initialized = False

    def is_initialized(self) -> bool:
        return self._initialized

    def init(self, address: str | None = None, **kwargs: Any) -> None:
        self.addresses.append(address)
        if self.init_error is not None:
            raise self.init_error
        self._initialized = True

    def remote(self, **options: Any) -> Callable[[Callable[..., Any]], _RemoteFunction]:
        def wrap(fn: Callable[..., Any]) -> _RemoteFunction:
            def counted(*args: Any) -> Any:
                self.tasks += 1
                return fn(*args)

            return _RemoteFunction(counted)

        return wrap

    def wait(self, refs: list[_Ref], num_returns: int = 1) -> tuple[list[_Ref], list[_Ref]]:
        return refs[:num_returns], refs[num_returns:]

    def get(self, ref: _Ref) -> Any:
        return ref.result

    def cancel(self, ref: _Ref) -> None:
        pass
