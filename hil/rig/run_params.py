"""The run's controller parameters, for every part of the rig that needs them.

The ECU process loads ``lcacc run --params FILE`` itself (``lcacc_ecu.cli``); the plant process
gets the same file, and ``lcacc compare`` judges its claims against it. This is the one place in
``hil`` that turns "the run's params file, or none" into a :class:`Params`.
"""

from __future__ import annotations

from pathlib import Path

from lcacc_ecu.config import load_params, load_profile
from lcacc_ecu.core.params import Params


def run_params(params_file: str | Path | None, profile: str = "product") -> Params:
    """The overrides of ``params_file`` on the profile's calibration (``--profile``); the
    profile alone without a file. A bad file raises ``lcacc_ecu.core.params.ParamError``."""
    base = load_profile(profile)
    return load_params(params_file, base) if params_file else base
