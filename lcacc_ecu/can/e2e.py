"""AUTOSAR E2E profile 2 protection of frames, on top of cantools' own helpers.

Layout of every protected message of the contract (profile 2): byte 0 is the CRC (CRC-8H2F over
bytes 1..DLC-1 followed by the data ID), the low nibble of byte 1 is the 4-bit alive counter
(field ``COUNTER``). Each protected message has its own data ID, taken from the DBC message
attribute ``E2EDataID``; the profile's 16-entry DataIDList repeats that one ID, so the CRC
binds a frame to its message ("a data ID per message") while the counter is checked separately.

The CRC itself is computed by ``cantools.autosar.apply_profile2_crc`` / ``check_profile2_crc``;
this module only attaches the metadata those functions read and names the signals. The per-frame
hot paths (:func:`protect_id`, :func:`crc_ok_id`) take the message's data ID looked up once
(:func:`fixed_data_id`) and compute the same CRC-8H2F over the same bytes with a 256-entry table
(:func:`crc8h2f`, ~1 us a frame instead of ~7 us through ``crccheck``; tests check it against
cantools' ``compute_profile2_crc``): the in-process loop computes ~33 CRCs per step.
"""

from __future__ import annotations

from typing import Any

from cantools.autosar import apply_profile2_crc, check_profile2_crc
from cantools.database.can import Database, Message
from cantools.database.can.formats.arxml import AutosarEnd2EndProperties, AutosarMessageSpecifics

from lcacc_ecu.can.names import field_name, signal_name

CRC_SIGNAL = "CRC"  # field names (lcacc_ecu.can.names)
COUNTER_SIGNAL = "COUNTER"
COUNTER_MODULO = 16  # profile 2 alive counter: 4 bits
COUNTER_START_BIT = 8  # ... in the low nibble of byte 1, after the CRC in byte 0
PROFILE_ATTRIBUTE = "E2EProfile"
DATA_ID_ATTRIBUTE = "E2EDataID"
PROFILE_2 = "Profile2"
CRC8H2F_POLY, CRC8H2F_INIT, CRC8H2F_XOR = 0x2F, 0xFF, 0xFF  # AUTOSAR CRC-8H2F (Crc8Autosar)


def _crc8_table(poly: int) -> tuple[int, ...]:
    """Register after shifting each byte value through the MSB-first polynomial ``poly``."""
    table = []
    for byte in range(256):
        reg = byte
        for _ in range(8):
            reg = ((reg << 1) ^ poly) & 0xFF if reg & 0x80 else (reg << 1) & 0xFF
        table.append(reg)
    return tuple(table)


_CRC8H2F = _crc8_table(CRC8H2F_POLY)


def crc8h2f(payload: bytes, data_id: int) -> int:
    """Profile 2 CRC of a whole payload: CRC-8H2F over bytes 1.. followed by the data ID."""
    table, crc = _CRC8H2F, CRC8H2F_INIT
    for byte in payload[1:]:
        crc = table[crc ^ byte]
    return table[crc ^ (data_id & 0xFF)] ^ CRC8H2F_XOR


def _attribute(message: Message, name: str) -> Any:
    """A DBC message attribute value (with the definition's default), or None if undefined."""
    if message.dbc is None:
        return None
    attr = message.dbc.attributes.get(name)
    definition: Any
    value: Any
    if attr is not None:
        value = attr.value
        definition = attr.definition
    else:
        definitions: dict[str, Any] = message.dbc.attribute_definitions or {}
        definition = definitions.get(name)
        if definition is None:
            return None
        value = definition.default_value
    if definition.type_name == "ENUM" and isinstance(value, int):
        return definition.choices[value]
    return value


def attach_e2e(db: Database) -> None:
    """Give every message whose ``E2EProfile`` is Profile2 cantools' E2E properties.

    Raises ValueError when a protected message lacks the CRC/COUNTER signals at the profile 2
    positions or when two messages share a data ID (the CRC would no longer tell them apart).
    """
    seen: dict[int, str] = {}
    for message in db.messages:
        if _attribute(message, PROFILE_ATTRIBUTE) != PROFILE_2:
            continue
        data_id = int(_attribute(message, DATA_ID_ATTRIBUTE) or 0)
        if data_id in seen:
            raise ValueError(f"{message.name}: E2EDataID {data_id} already used by {seen[data_id]}")
        seen[data_id] = message.name
        crc = message.get_signal_by_name(signal_name(message, CRC_SIGNAL))
        counter = message.get_signal_by_name(signal_name(message, COUNTER_SIGNAL))
        if (crc.start, crc.length, counter.start, counter.length) != (0, 8, COUNTER_START_BIT, 4):
            raise ValueError(f"{message.name}: profile 2 needs CRC at 0|8 and COUNTER at 8|4")
        props = AutosarEnd2EndProperties()
        props.category = PROFILE_2
        props.data_ids = [data_id] * COUNTER_MODULO
        props.payload_length = message.length
        specifics = message.autosar or AutosarMessageSpecifics()
        specifics.e2e = props
        message.autosar = specifics


def is_e2e_signal(message: Message, signal: str) -> bool:
    """True for the CRC and alive counter signals (filled by the sender, not by a caller)."""
    return field_name(message, signal) in (CRC_SIGNAL, COUNTER_SIGNAL)


def is_protected(message: Message) -> bool:
    """True when the message carries a profile 2 CRC and alive counter."""
    return message.autosar is not None and message.autosar.e2e is not None


def data_id(message: Message) -> int | None:
    """The message's E2E data ID, or None if it is not protected."""
    if not is_protected(message):
        return None
    assert message.autosar is not None and message.autosar.e2e is not None
    ids = message.autosar.e2e.data_ids
    return ids[0] if ids else None


def fixed_data_id(message: Message) -> int | None:
    """The one data ID of a protected message whose CRC may be computed from the ID alone.

    That holds when all 16 DataIDList entries are equal (as :func:`attach_e2e` sets them) and
    the protected length is the whole frame; then ``compute_profile2_crc(payload, id)`` equals
    ``compute_profile2_crc(payload, message)`` for every payload of the message's length.
    None otherwise (not protected, or a per-counter ID list from some other database).
    """
    if not is_protected(message):
        return None
    assert message.autosar is not None and message.autosar.e2e is not None
    props = message.autosar.e2e
    ids = props.data_ids
    if not ids or len(ids) != COUNTER_MODULO or len(set(ids)) != 1:
        return None
    if props.payload_length != message.length or message.length < 2:
        return None
    return ids[0]


def protect(payload: bytes, message: Message) -> bytes:
    """Write the profile 2 CRC into byte 0 of an encoded payload (counter already in byte 1)."""
    result = apply_profile2_crc(payload, message)
    if result is None:
        raise ValueError(f"{message.name} is not E2E profile 2 protected")
    return bytes(result)


def protect_id(payload: bytes, data_id: int) -> bytes:
    """:func:`protect` for a payload of the message's length, with its :func:`fixed_data_id`."""
    return bytes((crc8h2f(payload, data_id),)) + payload[1:]


def crc_ok(payload: bytes, message: Message) -> bool:
    """Check the profile 2 CRC of a received payload of the right length."""
    return bool(check_profile2_crc(payload, message))


def crc_ok_id(payload: bytes, data_id: int) -> bool:
    """:func:`crc_ok` for a payload of the message's length, with its :func:`fixed_data_id`."""
    return len(payload) >= 2 and crc8h2f(payload, data_id) == payload[0]


def counter_of(payload: bytes) -> int:
    """The profile 2 alive counter of a payload (low nibble of byte 1)."""
    return payload[1] & 0x0F
