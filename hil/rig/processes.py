"""Child node processes: start them so none outlives the launcher, stop them in order.

Each node is a separate OS process (``python -m lcacc_ecu ...`` / ``python -m hil ...``)
whose output goes to a log file in the run folder. On Linux the child gets
``PR_SET_PDEATHSIG`` = SIGTERM, so even a launcher killed with SIGKILL leaves no orphan.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from lcacc_ecu.process import Stop

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


@dataclass
class Node:
    """A running node: name, process and its log file."""

    name: str
    argv: list[str]
    log_path: Path
    process: subprocess.Popen[bytes] = field(init=False)
    _log: IO[bytes] = field(init=False, repr=False)

    @property
    def started(self) -> bool:
        return hasattr(self, "process")

    def terminate(self) -> None:
        """Ask the node to stop (SIGTERM), without waiting."""
        if self.process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.process.send_signal(signal.SIGTERM)

    def start(self, env: dict[str, str] | None = None) -> Node:
        # owner only: a node's log is the user's business (docs/security.md)
        fd = os.open(self.log_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        os.fchmod(fd, 0o600)  # an older log of the same name kept its mode
        self._log = os.fdopen(fd, "wb")
        preexec = _die_with_parent if sys.platform.startswith("linux") else None
        self.process = subprocess.Popen(  # our own interpreter and module
            self.argv,
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=env,
            preexec_fn=preexec,  # only prctl
        )
        return self

    @property
    def returncode(self) -> int | None:
        return self.process.poll()

    def stop(self, timeout_s: float = 5.0) -> int:
        """SIGTERM, wait, then SIGKILL; returns the exit status."""
        if self.process.poll() is None:
            self.terminate()
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self._log.close()
        return self.process.returncode

    def tail(self, lines: int = 15) -> str:
        """Last lines of the node's log, for error reports."""
        with contextlib.suppress(ValueError, AttributeError):  # closed or never opened
            self._log.flush()
        try:
            text = self.log_path.read_text(encoding="utf-8", errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])


def python_module_argv(module: str, *args: str) -> list[str]:
    """argv running ``module`` with this interpreter (same venv as the launcher)."""
    return [sys.executable, "-m", module, *args]


def describe_exit(code: int | None) -> str:
    """'exit status 3' or 'killed by SIGKILL'."""
    if code is None:
        return "still running"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit status {code}"


def wait_any(nodes: list[Node], until: float, poll_s: float = 0.05,
             stop: Stop | None = None) -> Node | None:
    """Block until one node exits (return it), ``stop.is_set()`` or the monotonic deadline
    passes (None)."""
    while time.monotonic() < until and not (stop is not None and stop.is_set()):
        for node in nodes:
            if node.returncode is not None:
                return node
        time.sleep(poll_s)
    return None


def child_env() -> dict[str, str]:
    """Environment for nodes: ours, with unbuffered output so logs are complete on a crash."""
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    return env
