"""`lcacc diag`: a UDS tester for the ECU (read/clear DTCs, DIDs, sessions, reset, unlock)."""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import click

from lcacc_ecu.can.bus import BusOptions
from lcacc_ecu.cli_options import ConfigError, FiniteFloatRange, bus_options, open_cli_bus
from lcacc_ecu.process import stop_on_signals


def _did(text: str) -> int:
    from lcacc_ecu.diag.dids import parse_did

    try:
        return parse_did(text)
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc


def _mask(text: str) -> int:
    try:
        value = int(text, 0)
    except ValueError:
        raise click.BadParameter(f"{text!r} is not a number (e.g. 0x08)") from None
    if not 0 <= value <= 0xFF:
        raise click.BadParameter(f"{text!r}: a status mask is one byte (0x00..0xFF)")
    return value


class _Tester:
    """What the group's options say: how to reach the ECU and how to print."""

    def __init__(self, bus_opts: BusOptions, timeout_s: float, as_json: bool,
                 secret: bytes | None = None) -> None:
        self.bus_opts, self.timeout_s, self.as_json = bus_opts, timeout_s, as_json
        self.secret = secret

    def run(self, action, render) -> None:
        """Open the bus, run ``action(client)``, print its result; UDS errors exit 1."""
        from udsoncan.exceptions import (
            InvalidResponseException,
            NegativeResponseException,
            TimeoutException,
            UnexpectedResponseException,
        )

        from hil.third_node.diag_client import NoSecret, uds_client
        from lcacc_ecu.diag.addressing import RESPONSE

        bus = open_cli_bus(self.bus_opts, ids=[RESPONSE])
        try:
            with uds_client(bus, self.timeout_s, secret=self.secret) as client:
                result = action(client)
        except NegativeResponseException as exc:
            from lcacc_ecu.diag.server import REFUSAL_REASONS

            r = exc.response
            service = r.service
            assert service is not None  # a negative response names the service it answers
            reason = REFUSAL_REASONS.get((service.request_id(), int(r.code or 0)))
            self._fail(f"negative response to {service.get_name()}: {r.code_name} "
                       f"(0x{r.code:02X})" + (f": {reason}" if reason else ""),
                       {"nrc": r.code, "nrc_name": r.code_name, "reason": reason})
        except TimeoutException:
            self._fail(f"no response from the ECU (0x7E0 -> 0x7E8) within {self.timeout_s:g} s:"
                       " is `lcacc ecu` running on this bus?", {"error": "timeout"})
        except (InvalidResponseException, UnexpectedResponseException) as exc:
            self._fail(f"invalid response from the ECU: {exc}", {"error": str(exc)})
        except NoSecret as exc:
            self._fail(str(exc), {"error": "no secret"}, status=2)
        finally:
            bus.shutdown()
        if self.as_json:
            click.echo(json.dumps(result))
        else:
            render(result)

    def _fail(self, text: str, data: dict[str, Any], status: int = 1) -> None:
        if self.as_json:
            click.echo(json.dumps({"ok": False, **data}))
        click.echo(f"error: {text}", err=True)
        sys.exit(status)


@click.group("diag")
@bus_options
@click.option("--timeout", type=FiniteFloatRange(min=0.05, max=60.0), default=1.0,
              show_default=True, help="Seconds to wait for each response (P2 client).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--uds-secret-file", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="The ECU's SecurityAccess secret (hex), for `unlock` and "
              "`write`: a run's RUN/uds.key; default: $LCACC_UDS_SECRET.")
@click.pass_context
def diag_command(ctx: click.Context, bus_opts: BusOptions, timeout: float,
                 as_json: bool, uds_secret_file: Path | None) -> None:
    """UDS (ISO 14229) tester on ISO-TP 0x7E0/0x7E8 (docs/diagnostics.md)."""
    from lcacc_ecu.diag.security import parse_secret, secret_from_env

    secret: bytes | None

    try:
        if uds_secret_file is not None:
            secret = parse_secret(uds_secret_file.read_text(), f"--uds-secret-file "
                                  f"{uds_secret_file}")
        else:
            secret = secret_from_env(os.environ)
    except OSError as exc:
        raise click.BadParameter(f"cannot read it: {exc.strerror}",
                                 param_hint="--uds-secret-file") from None
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None
    ctx.obj = _Tester(bus_opts, timeout, as_json, secret)


@diag_command.command("read-dtc")
@click.option("--mask", default="0x2F", show_default=True,
              help="Status mask: report DTCs with (status & mask) != 0; 0x08 = confirmed, "
              "0x2F = failed at some time since the last clear, 0xFF = every DTC.")
@click.pass_obj
def read_dtc_command(t: _Tester, mask: str) -> None:
    """DTCs matching a status mask, with status bits, snapshot and occurrence counter."""
    from hil.third_node.diag_client import read_dtcs

    m = _mask(mask)

    def render(dtcs: list[dict[str, Any]]) -> None:
        click.echo(f"{len(dtcs)} DTC(s) with status & 0x{m:02X}")
        for d in dtcs:
            click.echo(f"{d['code']} ({d['dtc']}) {d['name']}: status 0x{d['status']:02X} "
                       f"[{', '.join(d['status_bits'])}], occurrences {d['occurrences']}")
            if d["snapshot"]:
                s = d["snapshot"]
                click.echo(f"    first failure: t={s.get('ecu_time')} s, speed "
                           f"{s.get('speed')} m/s, mode {s.get('mode')}, input valid "
                           f"0x{s.get('input_valid', 0):04X}")

    t.run(lambda c: read_dtcs(c, m), render)


@diag_command.command("clear-dtc")
@click.pass_obj
def clear_dtc_command(t: _Tester) -> None:
    """ClearDiagnosticInformation for all groups (0xFFFFFF)."""
    t.run(lambda c: (c.clear_dtc(0xFFFFFF), {"cleared": True})[1],
          lambda _: click.echo("DTC memory cleared"))


@diag_command.command("read")
@click.argument("did", nargs=-1, required=True)
@click.pass_obj
def read_command(t: _Tester, did: tuple[str, ...]) -> None:
    """ReadDataByIdentifier: DIDs as hex (F190) or names (vin, mode, a_des, ...)."""
    from hil.third_node.diag_client import read_dids
    from lcacc_ecu.diag.dids import TABLE

    numbers = [_did(d) for d in did]
    for n in numbers:
        if n not in TABLE:
            known = ", ".join(f"{k:04X} {d.name}" for k, d in TABLE.items())
            raise ConfigError(f"DID {n:04X} is not in the ECU's table (known: {known})")

    def render(values: dict[str, Any]) -> None:
        from lcacc_ecu.diag.dids import by_name

        for name, value in values.items():
            try:
                d = by_name(name)
                click.echo(f"{d.did:04X} {name}: {value}{' ' + d.unit if d.unit else ''}")
            except KeyError:
                click.echo(f"{name}: {value}")

    t.run(lambda c: read_dids(c, numbers), render)


@diag_command.command("write")
@click.argument("did")
@click.argument("value")
@click.pass_obj
def write_command(t: _Tester, did: str, value: str) -> None:
    """WriteDataByIdentifier (extended session and SecurityAccess are done first)."""
    from hil.third_node.diag_client import write_did
    from lcacc_ecu.diag.dids import TABLE

    number = _did(did)
    d = TABLE.get(number)
    parsed: Any = value
    if d is not None and d.fmt not in ("ascii", "bytes"):
        try:
            parsed = float(value)
        except ValueError:
            raise ConfigError(f"VALUE {value!r}: {d.name} is a number in {d.unit or 'units'}") \
                from None
    if d is not None:  # a value the DID cannot carry is the user's, not the ECU's, to hear
        try:
            d.encode(parsed)
        except (ValueError, UnicodeEncodeError) as exc:
            raise ConfigError(f"VALUE {value!r}: {exc}") from None
    def write(c: Any) -> dict[str, Any]:
        write_did(c, number, parsed)
        return {"written": f"{number:04X}", "value": parsed}

    t.run(write, lambda r: click.echo(f"wrote {r['written']} = {r['value']}"))


@diag_command.command("session")
@click.argument("name", type=click.Choice(["default", "extended"]))
@click.pass_obj
def session_command(t: _Tester, name: str) -> None:
    """DiagnosticSessionControl (extended falls back to default after 5 s without requests)."""
    from hil.third_node.diag_client import session

    t.run(lambda c: session(c, name),
          lambda r: click.echo(f"session {r['session']} (P2 {r['p2_ms']} ms, "
                               f"P2* {r['p2_star_ms']} ms)"))


@diag_command.command("reset")
@click.pass_obj
def reset_command(t: _Tester) -> None:
    """ECUReset hard: the ECU restarts its controller (refused while engaged)."""
    from hil.third_node.diag_client import hard_reset

    def reset(c: Any) -> dict[str, Any]:
        hard_reset(c)
        return {"reset": "hard"}

    t.run(reset, lambda _: click.echo("ECU reset (hard)"))


@diag_command.command("unlock")
@click.pass_obj
def unlock_command(t: _Tester) -> None:
    """Extended session + SecurityAccess level 1 (docs/diagnostics.md: seed/key)."""
    from hil.third_node.diag_client import unlock

    def unlock_level_1(c: Any) -> dict[str, Any]:
        unlock(c)
        return {"unlocked": True}

    t.run(unlock_level_1,
          lambda _: click.echo("security access level 1 unlocked (extended session)"))


@diag_command.command("tester-present")
@click.option("--period", type=FiniteFloatRange(min=0.01, max=60.0), default=2.0,
              show_default=True, help="Seconds between TesterPresent requests.")
@click.option("--duration", type=FiniteFloatRange(min=0.0), default=None,
              help="Stop after this many seconds (default: until Ctrl-C).")
@click.pass_obj
def tester_present_command(t: _Tester, period: float, duration: float | None) -> None:
    """Keep the session alive: TesterPresent (suppress positive response) every PERIOD."""
    from hil.third_node.diag_client import tester_present

    stop = stop_on_signals()

    def loop(client) -> dict[str, Any]:
        sent = 0
        end = None if duration is None else time.monotonic() + duration
        next_t = time.monotonic()
        while not stop.is_set() and (end is None or time.monotonic() < end):
            tester_present(client)
            sent += 1
            next_t += period
            stop.wait(max(0.0, next_t - time.monotonic()))
        return {"sent": sent}

    t.run(loop, lambda r: click.echo(f"sent {r['sent']} TesterPresent request(s)"))
