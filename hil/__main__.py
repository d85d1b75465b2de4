"""`python -m hil ...` = `lcacc ...` (how the launcher starts the plant process)."""

from hil.entry import lcacc

lcacc()
