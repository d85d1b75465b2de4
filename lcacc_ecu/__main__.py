"""`python -m lcacc_ecu ...` = `lcacc-ecu ...` (how the launcher starts the ECU process)."""

from lcacc_ecu.entry import lcacc_ecu

lcacc_ecu()
