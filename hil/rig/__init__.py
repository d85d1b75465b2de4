"""Processes and buses: the plant node, the launcher, the embedded bus, the injector, the
monitor, frame-layer fault injection, and the paper comparison runner."""
