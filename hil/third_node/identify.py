"""What a device under test says about itself over UDS: VIN, software version, serial number.

Asked once, after the run (``lcacc run --ecu external``), on a bus connection of its own; a
device that does not answer, or refuses one identifier, is recorded as such - identification
is reported, never judged.
"""

from __future__ import annotations

from typing import Any

from lcacc_ecu.can.bus import BusOptions, open_bus
from lcacc_ecu.diag import dids

IDENTIFIERS = {"vin": dids.VIN, "software_version": dids.SOFTWARE_VERSION,
               "serial": dids.SERIAL}
TIMEOUT_S = 1.0  # per request; ours answers in ~3 ms (docs/diagnostics.md)


def identify(bus_opts: BusOptions, timeout_s: float = TIMEOUT_S) -> dict[str, Any]:
    """``{"answered": bool, "vin": str | None, ...}``; errors are described, not raised."""
    from hil.third_node.diag_client import uds_client

    out: dict[str, Any] = dict.fromkeys(IDENTIFIERS)
    out["answered"] = False
    try:
        bus = open_bus(bus_opts)
    except Exception as exc:  # the run is over; identification must not turn it into an error
        out["error"] = f"{type(exc).__name__}: {exc}"
        return out
    try:
        with uds_client(bus, timeout_s) as client:
            for name, did in IDENTIFIERS.items():
                try:
                    value = client.read_data_by_identifier([did]).service_data.values[did]
                except Exception as exc:  # a timeout, a negative response: this DID is unknown
                    out.setdefault("refused", {})[name] = type(exc).__name__
                    if not out["answered"] and "Timeout" in type(exc).__name__:
                        break  # silent to the first: no UDS server there, ask no more
                    continue
                out[name] = value if isinstance(value, str) else repr(value)
                out["answered"] = True
    except Exception as exc:  # the ISO-TP stack could not start on this bus
        out["error"] = f"{type(exc).__name__}: {exc}"
    finally:
        bus.shutdown()
    return out
