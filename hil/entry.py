"""The ``lcacc`` program's entry point: :func:`lcacc_ecu.entry.guarded` around the CLI."""

from __future__ import annotations

from lcacc_ecu.entry import guarded


def lcacc() -> None:
    """The ``lcacc`` program (and ``python -m hil``)."""
    guarded("hil.cli:entry")
