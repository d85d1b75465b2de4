"""What several commands share: a scenario or a parameter set loaded with a usage error
(exit 2) for a bad file, and a bus opened from the command line's options."""

from __future__ import annotations

from typing import TYPE_CHECKING

from lcacc_ecu.can.bus import BusOptions
from lcacc_ecu.cli_options import (
    ConfigError,
    open_cli_bus,
)

if TYPE_CHECKING:
    from lcacc_ecu.core.params import Params



def load_scenario_or_exit(ref: str):
    from hil.scenario.schema import ScenarioError, load_scenario

    try:
        return load_scenario(ref)
    except ScenarioError as exc:
        raise ConfigError(str(exc)) from exc


def run_params_or_exit(params_file: str | None, profile: str = "product") -> Params:
    """The run's parameters; a bad file fails before any process starts (exit 2)."""
    from hil.rig.run_params import run_params
    from lcacc_ecu.core.params import ParamError

    try:
        return run_params(params_file, profile)
    except ParamError as exc:  # the file unreadable, or a field out of its bounds
        raise ConfigError(f"bad parameter file: {exc}") from exc


def open_bus(bus_opts: BusOptions, consumed=None):
    return open_cli_bus(bus_opts, consumed=consumed)

