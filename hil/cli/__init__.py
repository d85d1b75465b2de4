"""`lcacc`: the HIL rig's command line, one module per command (cantools' layout).

A thin layer of subcommands over library calls; the ECU's own commands (`ecu`, `bench`,
`bench-can`, `rt-check`) come from :mod:`lcacc_ecu.cli`. Importing a command module loads
click and the option types only: each command imports its library when it runs, so
`lcacc --help` stays quick. Exit codes: 0 ok / all checks passed, 1 a check failed or a node
died, 2 usage or configuration error.
"""

from __future__ import annotations

import sys

import click

from hil.cli import (
    bus,
    calibrate,
    compare,
    diag,
    inject,
    monitor,
    panel,
    plant,
    replay,
    run,
    scenarios,
    send,
    sweep,
)
from hil.cli.scenarios import headline
from lcacc_ecu.can.lean_import import skip_mf4_support
from lcacc_ecu.cli import ECU_COMMANDS
from lcacc_ecu.cli_options import CleanGroup

__all__ = ["entry", "headline", "main"]


@click.group(cls=CleanGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="lcacc-hil")
def main() -> None:
    """HIL CAN ECU emulator of the LCACC controller (Dang et al., IEEE T-ITS 2015)."""


for _command in (scenarios.scenarios_command, run.run_command, sweep.sweep_command,
                 plant.plant_command, inject.inject_command, monitor.monitor_command,
                 panel.panel_command, compare.compare_command, replay.replay_command,
                 send.send_command, calibrate.calibrate_command, bus.bus_command,
                 diag.diag_command, *ECU_COMMANDS):
    main.add_command(_command)


def entry() -> None:
    """The ``lcacc`` program (console script, ``python -m hil``): :func:`main` in a process
    that loads python-can's MF4 support only when the command line names an .mf4 file."""
    skip_mf4_support(sys.argv[1:])
    main()
