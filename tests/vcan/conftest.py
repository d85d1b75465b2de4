"""SocketCAN tests: they need a real vcan0 (on a kernel without CAN: run via tools/vcan-run).

Every test in this folder gets the `vcan` marker and the session fixture `vcan0`. Without a
usable vcan0 the tests are skipped with the reason, except under CI=true, where a suite that
cannot run is a failure (a green CI must not hide that the SocketCAN path went untested).
"""

from __future__ import annotations

import os
from pathlib import Path

import can
import pytest

VCAN_CHANNEL = "vcan0"
HERE = Path(__file__).resolve().parent


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark the tests of this folder (the hook sees the whole session's items) with `vcan`."""
    for item in items:
        if Path(item.path).resolve().is_relative_to(HERE):
            item.add_marker(pytest.mark.vcan)


def socketcan_problem(channel: str) -> str | None:
    """Why python-can's socketcan interface cannot open channel, or None when it can."""
    try:
        bus = can.Bus(interface="socketcan", channel=channel)
    except (OSError, can.CanError) as exc:
        return f"{type(exc).__name__}: {exc}"
    bus.shutdown()
    return None


@pytest.fixture(scope="session", autouse=True)
def vcan0() -> str:
    """The SocketCAN channel name, once python-can has opened it; else skip (or fail in CI)."""
    problem = socketcan_problem(VCAN_CHANNEL)
    if problem is not None:
        reason = f"no vcan0: run through tools/vcan-run ({problem})"
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI=true and the SocketCAN suite cannot run: {reason}", pytrace=False)
        pytest.skip(reason)
    return VCAN_CHANNEL
