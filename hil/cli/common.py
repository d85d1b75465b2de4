"""What several commands share: a scenario loaded with a usage error (exit 2) for a bad file
(parameter files: ``lcacc_ecu.cli_options.load_ecu_params``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from lcacc_ecu.cli_options import ConfigError

if TYPE_CHECKING:
    from hil.scenario.schema import Scenario


def load_scenario_or_exit(ref: str) -> Scenario:
    """A built-in scenario or a scenario file; a bad one is a usage error naming the field."""
    from hil.scenario.schema import ScenarioError, load_scenario

    try:
        return load_scenario(ref)
    except ScenarioError as exc:
        raise ConfigError(str(exc)) from exc

