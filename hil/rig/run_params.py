"""The controller parameters of a run: the ``--params`` file, else the defaults.

The one place the rig builds the default :class:`Params`; the judge and the analysis are
handed the run's set and never construct their own.
"""

from __future__ import annotations

from lcacc_ecu.core.params import Params, load_params


def run_params(params_file: str | None) -> Params:
    """The parameter set the ECU of this run uses."""
    return load_params(params_file) if params_file else Params()
