"""Signal names (the DBC's) and field names (the code's), and the one mapping between them.

AUTOSAR, and so ARXML and every converter to it, needs a signal name to be unique in the whole
database, so a field that several messages carry is named ``MESSAGE_FIELD`` in the DBC
(``OBJ_LO_GAP``, ``ECU_CMD_CRC``). The code speaks fields, one vocabulary for a family of
messages (``GAP`` of every OBJ_xx, ``CRC`` of every protected message).
"""

from __future__ import annotations

from cantools.database.can import Message


def field_name(message: Message, signal: str) -> str:
    """The field a DBC signal carries: its name without the ``MESSAGE_`` prefix."""
    return signal.removeprefix(message.name + "_")


def signal_name(message: Message, field: str) -> str:
    """The DBC signal that carries ``field`` in ``message`` (KeyError if none does)."""
    names = {s.name for s in message.signals}
    for candidate in (f"{message.name}_{field}", field):
        if candidate in names:
            return candidate
    raise KeyError(f"{message.name} has no field {field}")
