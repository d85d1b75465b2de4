"""Data identifiers (ReadDataByIdentifier 0x22 / WriteDataByIdentifier 0x2E): one table for
the ECU's server and the tester's client, so both sides encode a DID the same way.

Values are big-endian and scaled integers (``raw = round(value / scale)``) or space-padded
ASCII. :func:`codecs` gives udsoncan ``DidCodec`` objects for a client's configuration.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

import udsoncan

VIN = 0xF190
SOFTWARE_VERSION = 0xF195
SERIAL = 0xF18C
PARAMS_HASH = 0x0100
MODE = 0x0101
A_DES = 0x0102
TIME_GAP = 0x0103
INPUT_VALID = 0x0104
SPEED = 0x0105
ECU_TIME = 0x0106
CAL_TIME_GAP = 0x0110  # calibration: the default time gap (following.tau), writable


@dataclass(frozen=True, slots=True)
class DidDef:
    """One DID: struct format (or ``ascii``/``bytes`` of ``size``), scale, unit, meaning."""

    did: int
    name: str
    fmt: str  # struct format, or "ascii" / "bytes"
    size: int
    scale: float = 1.0
    unit: str = ""
    text: str = ""

    def encode(self, value: Any) -> bytes:
        """``value`` (physical) -> bytes; ValueError when it does not fit."""
        if self.fmt == "ascii":
            try:
                raw = str(value).encode("ascii")
            except UnicodeEncodeError:
                raise ValueError(f"{self.name}: ASCII characters only") from None
            if len(raw) > self.size:
                raise ValueError(f"{self.name}: at most {self.size} ASCII characters")
            return raw.ljust(self.size, b" ")
        if self.fmt == "bytes":
            raw = bytes(value)
            if len(raw) != self.size:
                raise ValueError(f"{self.name}: exactly {self.size} bytes")
            return raw
        raw_int = round(float(value) / self.scale)
        try:
            return struct.pack(self.fmt, raw_int)
        except struct.error:
            bits = 8 * struct.calcsize(self.fmt)
            lo, hi = ((-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if self.fmt[-1].islower()
                      else (0, (1 << bits) - 1))
            raise ValueError(f"{self.name}: {value!r} is outside {lo * self.scale:g}.."
                             f"{hi * self.scale:g}{' ' + self.unit if self.unit else ''}"
                             ) from None

    def decode(self, data: bytes) -> Any:
        """bytes -> physical value (str for ASCII, hex str for bytes, float/int else)."""
        if len(data) != self.size:
            raise ValueError(f"{self.name}: expected {self.size} bytes, got {len(data)}")
        if self.fmt == "ascii":
            return data.decode("ascii", errors="replace").rstrip(" \x00")
        if self.fmt == "bytes":
            return data.hex()
        (raw,) = struct.unpack(self.fmt, data)
        return raw if self.scale == 1.0 else round(raw * self.scale, 6)


TABLE: dict[int, DidDef] = {d.did: d for d in (
    DidDef(VIN, "vin", "ascii", 17, text="vehicle identification number (lcacc ecu --vin)"),
    DidDef(SOFTWARE_VERSION, "software_version", "ascii", 16, text="lcacc-hil package version"),
    DidDef(SERIAL, "serial", "ascii", 16, text="ECU serial number (lcacc ecu --serial)"),
    DidDef(PARAMS_HASH, "params_hash", "bytes", 8,
           text="first 8 bytes of SHA-256 of the active parameter set"),
    DidDef(MODE, "mode", ">B", 1, text="controller mode (0 OFF, 1 CC, 2 ACC, 3 LCACC, 4 FAULT)"),
    DidDef(A_DES, "a_des", ">h", 2, 0.001, "m/s^2", "commanded acceleration"),
    DidDef(TIME_GAP, "time_gap", ">H", 2, 0.001, "s", "effective (targeted) time gap"),
    DidDef(INPUT_VALID, "input_valid", ">H", 2,
           text="bit n = validity of ECU_CONSUMED[n] (as ECU_DIAG.INPUT_VALID)"),
    DidDef(SPEED, "speed", ">H", 2, 0.01, "m/s", "host speed (last valid)"),
    DidDef(ECU_TIME, "ecu_time", ">I", 4, 0.001, "s", "ECU time (simulated time in lock-step)"),
    DidDef(CAL_TIME_GAP, "cal_time_gap", ">H", 2, 0.001, "s",
           "calibration: default time gap; write needs extended session + SecurityAccess"),
)}
#: DIDs of a DTC snapshot record (record number 1), in record order.
SNAPSHOT_DIDS: tuple[int, ...] = (SPEED, MODE, ECU_TIME, INPUT_VALID)
SNAPSHOT_RECORD = 0x01
#: DTC extended data record 0x01: the occurrence counter (1 byte).
OCCURRENCE_RECORD = 0x01


def by_name(name: str) -> DidDef:
    for d in TABLE.values():
        if d.name == name:
            return d
    raise KeyError(name)


def parse_did(text: str) -> int:
    """A DID from the command line: hex (``F190``, ``0xF190``) or a table name (``vin``)."""
    try:
        return by_name(text.lower()).did
    except KeyError:
        pass
    try:
        value = int(text, 16)
    except ValueError:
        names = ", ".join(d.name for d in TABLE.values())
        raise ValueError(f"unknown DID {text!r}: give hex (e.g. F190) or one of {names}") \
            from None
    if not 0 <= value <= 0xFFFF:
        raise ValueError(f"DID {text!r} is not 16 bits")
    return value


class _Codec(udsoncan.DidCodec):
    def __init__(self, d: DidDef) -> None:
        self.d = d

    def encode(self, *did_value: Any) -> bytes:
        return self.d.encode(did_value[0])

    def decode(self, did_payload: bytes) -> Any:
        return self.d.decode(bytes(did_payload))

    def __len__(self) -> int:
        return self.d.size


def codecs() -> dict[int, udsoncan.DidCodec]:
    """udsoncan ``data_identifiers`` configuration for every DID of :data:`TABLE`."""
    return {did: _Codec(d) for did, d in TABLE.items()}
