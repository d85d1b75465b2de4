"""The canonical DBC of the project and its loader.

``DBC_PATH`` is the file shipped inside the package (``dbc/lcacc.dbc`` in the repository is a
symlink to it). :func:`load_database` parses it once per process and attaches the AUTOSAR E2E
profile 2 metadata (see :mod:`lcacc_ecu.can.e2e`), so every node works from one identical,
read-only database object.

Why E2E metadata is attached here: cantools reads ``message.autosar.e2e`` only from ARXML. The
DBC keeps the contract in one file for cantools, SavvyCAN and CANoe users alike, so it carries
the E2E data as message attributes (``E2EProfile``, ``E2EDataID``) and this loader turns them
into cantools' own ``AutosarEnd2EndProperties``; then ``cantools.autosar.apply_profile2_crc`` and
``check_profile2_crc`` work on the message objects directly.

Signal names are unique in the whole database, the code speaks fields: see
:mod:`lcacc_ecu.can.names`.
"""

from __future__ import annotations

import functools
from pathlib import Path

import cantools
from cantools.database.can import Database, Message

from lcacc_ecu.can.e2e import attach_e2e
from lcacc_ecu.can.secoc import attach_secoc

DBC_PATH: Path = Path(__file__).with_name("lcacc.dbc")

#: The bit rate the whole contract is designed for (also the DBC's ``Baudrate`` attribute).
BITRATE: int = 500_000


@functools.cache
def load_database() -> Database:
    """Parse :data:`DBC_PATH` (strictly) once and return the shared database with E2E (and the
    SecOC layout of :mod:`lcacc_ecu.can.secoc`) attached.

    Treat the result as read-only: it is cached and shared by every caller in the process.
    """
    db = cantools.database.load_file(str(DBC_PATH), database_format="dbc", strict=True)
    assert isinstance(db, Database)
    attach_e2e(db)
    attach_secoc(db)  # the layout of the optional authenticated frames (can.secoc)
    return db


def cycle_time_s(message: Message) -> float | None:
    """The message's ``GenMsgCycleTime`` in seconds, or None for event (spontaneous) messages."""
    return message.cycle_time / 1000.0 if message.cycle_time else None
