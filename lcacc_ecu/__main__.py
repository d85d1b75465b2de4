"""`python -m lcacc_ecu ...` = `lcacc-ecu ...` (how the launcher starts the ECU process)."""

from lcacc_ecu.cli import entry

entry()
