"""Helpers shared by the rclpy tests."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rclpy.context import Context
    from rclpy.executors import Executor


def spin_until(executor: Executor, predicate: Callable[[], object], timeout_s: float, step_s: float = 0.05) -> bool:
    """Spin ``executor`` until ``predicate()`` holds or ``timeout_s`` (wall s) elapses; the last check's result."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=step_s)
    return bool(predicate())


def spin_for(executor: Executor, seconds: float, step_s: float = 0.01) -> None:
    """Spin ``executor`` for ``seconds`` of wall time (let messages settle)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=step_s)


@contextmanager
def fresh_context() -> Iterator[Context]:
    """A fresh, initialised rclpy context on this session's domain id (conftest.domain_id), shut down on exit."""
    import rclpy
    from conftest import domain_id
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=domain_id())
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)
