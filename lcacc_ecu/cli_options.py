"""Click options shared by every node: python-can bus selection, as python-can users expect.

Unset options fall through to python-can's own configuration (config file, CAN_INTERFACE /
CAN_CHANNEL / CAN_BITRATE environment variables) inside :func:`lcacc_ecu.can.bus.open_bus`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from lcacc_ecu.can.bus import BusError, BusOptions, open_bus, redact
from lcacc_ecu.config import load_params, load_profile
from lcacc_ecu.core.params import PROFILES, ParamError, Params


class ConfigError(click.ClickException):
    """A bad configuration (scenario, parameter file, bus): exits 2 like a usage error."""

    exit_code = 2


class CleanGroup(click.Group):
    """A command group from which no traceback reaches the user: an exception no command
    handled becomes one line (exit 2 for unreadable or corrupt inputs, else exit 1)."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except (click.exceptions.Exit, click.ClickException, click.Abort, SystemExit):
            raise
        except KeyboardInterrupt:  # Ctrl-C in a command without its own handler: as a shell
            from lcacc_ecu.entry import exit_interrupted  # reports it (click: "Aborted!", 1)

            exit_interrupted()
        except (UnicodeDecodeError, RecursionError) as exc:
            raise ConfigError(f"unreadable input: {type(exc).__name__}: {exc}") from exc
        except OSError as exc:
            import errno

            what = "disk full" if exc.errno in (errno.ENOSPC, errno.EDQUOT) else \
                (exc.strerror or str(exc))
            click.echo(f"error: {what}" + (f": {exc.filename}" if exc.filename else ""),
                       err=True)
            ctx.exit(1)
        except Exception as exc:
            from lcacc_ecu.can.dbc import DBC_PATH

            if type(exc).__module__.startswith("cantools") or "dbc" in str(exc).lower():
                raise ConfigError(f"the DBC {DBC_PATH} cannot be loaded ({type(exc).__name__}: "
                                  f"{' '.join(str(exc).split())[:200]}): reinstall the "
                                  "package or restore the file") from exc
            click.echo(f"error: internal error, please report: {type(exc).__name__}: {exc}",
                       err=True)
            ctx.exit(1)


def _describe(opts: BusOptions) -> str:
    bits = [f"-i {opts.interface}" if opts.interface else "interface from python-can config",
            *([f"-c {opts.channel}"] if opts.channel else []),
            *([f"--can-config {opts.config}"] if opts.config else [])]
    return " ".join(bits)


def bus_open_error(opts: BusOptions, exc: BaseException) -> ConfigError:
    """One line naming the bus and a hint, for any failure to open it."""
    if isinstance(exc, BusError):
        return ConfigError(str(exc))
    text = str(exc) or type(exc).__name__
    if isinstance(exc, ConnectionRefusedError) or "refused" in text.lower():
        hint = "is the bus server running at that address?"
    elif isinstance(exc, (FileNotFoundError, ImportError)) or "No such device" in text \
            or "Address family not supported" in text:
        hint = ("is that CAN device up and the kernel's CAN support loaded? (ip link; "
                "without CAN hardware omit -i: `lcacc run` embeds a bus)")
    elif isinstance(exc, PermissionError):
        hint = "no permission to open it"
    else:
        hint = "check --interface/--channel, CAN_* variables and the python-can config file"
    text = " ".join(text.split())
    return ConfigError(redact(f"cannot open the CAN bus ({_describe(opts)}): {text} - {hint}"))


def secoc_from_env() -> Any:
    """The SecOC signer/verifier of this process when ``LCACC_SECOC_KEY`` holds a key (the run's
    ``secoc.key``), else None; a malformed key is a one-line :class:`ConfigError` (exit 2)."""
    import os

    from lcacc_ecu.can.secoc import key_from_env

    try:
        key = key_from_env(os.environ)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if key is None:
        return None
    from lcacc_ecu.can.dbc import load_database
    from lcacc_ecu.can.secoc import SecOc

    return SecOc(key, load_database())


def open_cli_bus(opts: BusOptions, consumed: Any = None, ids: Any = None,
                 secoc: Any = None) -> Any:
    """Open the bus for a command, secured (:mod:`lcacc_ecu.can.secoc`) with ``secoc`` or, when
    none is given, with the key in the environment; any failure is a one-line
    :class:`ConfigError` (exit 2)."""
    secoc = secoc if secoc is not None else secoc_from_env()
    try:
        return open_bus(opts, consumed=consumed, ids=ids, secoc=secoc)
    except Exception as exc:  # python-can raises many kinds; the user needs one line
        raise bus_open_error(opts, exc) from exc


def check_writable(path: Any, what: str) -> None:
    """Exit 2 up front when ``path`` (a file to be written later) cannot be written."""
    import os
    from pathlib import Path

    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{what} {p}: is a folder, not a file")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise ConfigError(f"{what} {p}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise ConfigError(f"{what} {p}: not writable (permissions)")


class FiniteFloatRange(click.FloatRange):
    """click's FloatRange without NaN and infinity, which pass its comparisons (a
    ``--lockstep-timeout nan`` was accepted and meant 'never')."""

    name = "finite float range"

    def convert(self, value: Any, param: Any, ctx: Any) -> Any:
        rv = super().convert(value, param, ctx)
        if not math.isfinite(rv):
            self.fail(f"{value!r} is not a finite number.", param, ctx)
        return rv


def read_channel_file(path: Path, channel: str | None) -> str:
    """The channel named by ``--channel-file`` (its first line); a usage error (exit 2) when
    -c is given too, or the file is unreadable or empty."""
    if channel is not None:
        raise click.UsageError("give the channel with -c or --channel-file, not both")
    try:
        text = path.read_text(encoding="utf-8", errors="replace").strip()
    except OSError as exc:
        raise click.BadParameter(f"{path}: {exc.strerror or exc}",
                                 param_hint="'--channel-file'") from exc
    if not text:
        raise click.BadParameter(f"{path} is empty (a run's bus.url holds its URL while the "
                                 "run lasts)", param_hint="'--channel-file'")
    return text.splitlines()[0].strip()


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
        "--channel-file",
        type=click.Path(dir_okay=False, path_type=Path),
        default=None,
        help="Read the channel from this file, e.g. a run's bus.url: a secret URL given with "
        "-c is in the command line, which every local user can read (ps).",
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
        channel_file: Path | None,
        bitrate: int | None,
        can_config: str | None,
        **kwargs: Any,
    ) -> Any:
        if channel_file is not None:
            channel = read_channel_file(channel_file, channel)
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


def profile_option(default: str):
    """``--profile`` (as ``profile``): which shipped calibration (lcacc_ecu/profiles/) the ECU
    runs; ``--params`` overrides values of it."""
    return click.option("--profile", type=click.Choice(PROFILES), default=default,
                        show_default=True,
                        help="Calibration: 'product' (this ECU) or 'paper' (the paper's "
                        "controller as written: eq. 6, one dual-target MPC, no ISO envelope).")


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


def rt_options(default_priority: int, priority_help: str, min_priority: int = 1):
    """``--rt``, ``--rt-priority N`` (implies ``--rt``), ``--cpu N``, passed as ``rt_request``
    (an :class:`lcacc_ecu.rt.RtRequest`); real-time clock only, see :func:`check_rt_clock`."""

    def decorate(func: Callable[..., Any]) -> Callable[..., Any]:
        @click.option("--rt", is_flag=True,
                      help="Real-time node: SCHED_FIFO, locked memory, garbage collection only "
                      "in the cycle's slack; without permission it runs normally and says so.")
        @click.option("--rt-priority", type=click.IntRange(min=min_priority, max=99),
                      default=None, help=f"{priority_help} (default {default_priority}; "
                      "implies --rt).")
        @click.option("--cpu", type=click.IntRange(min=0), default=None,
                      help="Pin the node to this CPU (os.sched_setaffinity).")
        @functools.wraps(func)
        def wrapper(*args: Any, rt: bool, rt_priority: int | None, cpu: int | None,
                    **kwargs: Any) -> Any:
            from lcacc_ecu.rt import RtError, RtRequest, check

            request = RtRequest(rt=rt or rt_priority is not None,
                                priority=default_priority if rt_priority is None
                                else rt_priority, cpu=cpu)
            try:
                check(request)
            except RtError as exc:
                raise ConfigError(str(exc)) from exc
            return func(*args, rt_request=request, **kwargs)

        return wrapper

    return decorate


def check_rt_clock(request: Any, clock: str) -> None:
    """The real-time options belong to the real-time clock: exit 2 with a hint in lock-step."""
    if clock == "lockstep" and (request.rt or request.cpu is not None):
        given = "--rt" if request.rt else "--cpu"
        raise ConfigError(f"{given} needs the real-time clock: add --clock realtime (a "
                          "lock-step run is deterministic whatever the scheduling, so it "
                          "takes no real-time settings)")


def load_ecu_params(params_file: str | None, controller: str | None,
                    solver: str | None, profile: str = "product") -> Params:
    """The profile's calibration, then the file, then command-line choices; errors exit 2."""
    try:
        base = load_profile(profile)
        params = load_params(params_file, base) if params_file else base
    except ParamError as exc:  # the file unreadable, or a field out of its bounds
        raise ConfigError(f"bad parameter file: {exc}") from exc
    if controller:
        params = params.replace(controller=controller)
    if solver:
        params = params.replace(solver=dataclasses.replace(params.solver, backend=solver))
    return params
