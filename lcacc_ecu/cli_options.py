"""Click options shared by every node: python-can bus selection, as python-can users expect.

Unset options fall through to python-can's own configuration (config file, CAN_INTERFACE /
CAN_CHANNEL / CAN_BITRATE environment variables) inside :func:`lcacc_ecu.can.bus.open_bus`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import click

from lcacc_ecu.can.bus import BusOptions


class ConfigError(click.ClickException):
    """A bad configuration (scenario, parameter file, bus): exits 2 like a usage error."""

    exit_code = 2


def bus_options(func: Callable[..., Any]) -> Callable[..., Any]:
    """Add --interface/--channel/--bitrate/--can-config and pass ``bus_opts: BusOptions``."""

    @click.option(
        "--interface",
        "-i",
        default=None,
        help="python-can interface: socketcan, pcan, kvaser, vector, slcan, gs_usb, virtual, "
        "remote, ... (default: python-can config / CAN_INTERFACE; `lcacc run` embeds a bus).",
    )
    @click.option(
        "--channel",
        "-c",
        default=None,
        help="Channel of that interface, e.g. vcan0, can0, PCAN_USBBUS1, ws://127.0.0.1:PORT/.",
    )
    @click.option(
        "--bitrate",
        "-b",
        type=click.IntRange(min=10_000, max=1_000_000),
        default=None,
        help="Bitrate in bit/s for adapters that set it (the DBC is for 500000).",
    )
    @click.option(
        "--can-config",
        type=click.Path(exists=True, dir_okay=False),
        default=None,
        help="A python-can configuration file to read instead of the default locations.",
    )
    @functools.wraps(func)
    def wrapper(
        *args: Any,
        interface: str | None,
        channel: str | None,
        bitrate: int | None,
        can_config: str | None,
        **kwargs: Any,
    ) -> Any:
        opts = BusOptions(interface=interface, channel=channel, bitrate=bitrate, config=can_config)
        return func(*args, bus_opts=opts, **kwargs)

    return wrapper


#: The ECU's QP backend, overriding the parameter set's default (daqp) for one run.
solver_option = click.option(
    "--solver", type=click.Choice(["osqp", "daqp"]), default=None,
    help="QP backend of the ECU (default from the parameters: daqp).")


def params_option(help_text: str = "TOML file overriding controller parameters."):
    """``--params FILE`` (as ``params_file``): the controller parameter overrides."""
    return click.option("--params", "params_file", type=click.Path(exists=True, dir_okay=False),
                        default=None, help=help_text)


def bus_argv(opts: BusOptions) -> list[str]:
    """The command-line form of ``opts``, to start a child node on the same bus."""
    argv: list[str] = []
    if opts.interface:
        argv += ["--interface", opts.interface]
    if opts.channel:
        argv += ["--channel", opts.channel]
    if opts.bitrate:
        argv += ["--bitrate", str(opts.bitrate)]
    if opts.config:
        argv += ["--can-config", opts.config]
    return argv
