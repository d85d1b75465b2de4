"""The console programs' first lines: a signal that comes before a command is ready for it ends
the program with the documented status (130 for SIGINT, 143 for SIGTERM) and one line, never a
traceback or click's "Aborted!" with status 1.

Only the standard library is imported before the handler is in place: importing the command
line itself takes a few hundred milliseconds, and a Ctrl-C or a launcher's SIGTERM in that time
used to leave a KeyboardInterrupt traceback or a process killed by the signal. A command that
handles signals itself (``stop_on_signals``: the run, the nodes, the tools with loops) replaces
the SIGTERM handler and reports its own status.
"""

from __future__ import annotations

import importlib
import signal
import sys

SIGINT_STATUS = 128 + signal.SIGINT  # 130, as a shell reports a program that Ctrl-C stopped
SIGTERM_STATUS = 128 + signal.SIGTERM  # 143


def _terminate(signum: int, _frame: object) -> None:
    raise SystemExit(128 + signum)


def guarded(target: str) -> None:
    """Import ``module:function`` and call it, with SIGTERM exiting 143 until the command sets
    its own handler and an uncaught Ctrl-C exiting 130."""
    signal.signal(signal.SIGTERM, _terminate)
    try:
        module, _, name = target.partition(":")
        getattr(importlib.import_module(module), name)()
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        raise SystemExit(SIGINT_STATUS) from None


def lcacc_ecu() -> None:
    """The ``lcacc-ecu`` program (and ``python -m lcacc_ecu``)."""
    guarded("lcacc_ecu.cli:entry")
