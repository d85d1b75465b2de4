"""`python -m hil ...` = `lcacc ...` (how the launcher starts the plant process)."""

from hil.cli import entry

entry()
