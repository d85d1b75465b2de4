"""The console programs' first lines: a signal that comes before a command is ready for it ends
the program with the documented status (130 for SIGINT, 143 for SIGTERM), never a traceback
or click's "Aborted!" with status 1.

Only the standard library is imported before the handler is in place: importing the command
line itself takes a few hundred milliseconds, and a Ctrl-C or a launcher's SIGTERM in that time
used to leave a KeyboardInterrupt traceback or a process killed by the signal. A command that
handles signals itself (``stop_on_signals``: the run, the nodes, the tools with loops) replaces
the handlers and reports its own status.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import signal
import sys

SIGINT_STATUS = 128 + signal.SIGINT  # 130, as a shell reports a program that Ctrl-C stopped


def _exit_now(status: int) -> None:
    """Flush what was printed, then end the process without unwinding (see the callers)."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(status)


def _terminate(signum: int, _frame: object) -> None:
    """A signal before the command took over: end at once with 128 + its number, as the
    default action would end the process (nothing cleaned up either), with the documented
    status. Not an exception: ``SystemExit`` raised inside a library's import that catches
    everything (a bare ``except:``) was swallowed, and the run went on to exit 0 (SIGTERM at
    0.3 s, once in CI); a KeyboardInterrupt can be swallowed the same way."""
    _exit_now(128 + signum)


def interrupt_as_exception() -> None:
    """Ctrl-C raises KeyboardInterrupt again, for a command that finishes its work in an
    ``except KeyboardInterrupt`` (``lcacc sweep`` keeps its finished rows and says so)."""
    signal.signal(signal.SIGINT, signal.default_int_handler)


def exit_interrupted() -> None:
    """End the program as interrupted by Ctrl-C: one line, status 130.

    ``os._exit`` after flushing, not ``sys.exit``: a KeyboardInterrupt that arrived inside a
    nested ``PyRun_*`` call of an extension module being imported sets CPython's "unhandled
    KeyboardInterrupt" flag for good, and the interpreter then kills itself with SIGINT at
    exit (status -2) although the interrupt was handled (seen 3 in 14 times at 0.45-0.7 s).
    Nothing needs cleaning up here: a command with work to finish handles signals itself.
    """
    print("interrupted", file=sys.stderr)
    _exit_now(SIGINT_STATUS)


def guarded(target: str) -> None:
    """Import ``module:function`` and call it, with SIGINT and SIGTERM ending the program at
    once (130, 143) until the command sets its own handlers (``stop_on_signals``), or asks for
    Python's KeyboardInterrupt back (:func:`interrupt_as_exception`); an uncaught Ctrl-C then
    exits 130 too."""
    signal.signal(signal.SIGTERM, _terminate)
    signal.signal(signal.SIGINT, _terminate)
    try:
        module, _, name = target.partition(":")
        getattr(importlib.import_module(module), name)()
    except KeyboardInterrupt:
        exit_interrupted()


def lcacc_ecu() -> None:
    """The ``lcacc-ecu`` program (and ``python -m lcacc_ecu``)."""
    guarded("lcacc_ecu.cli:entry")
