"""The README's message table, generated from the DBC (never typed by hand).

:func:`render_table` gives the markdown; :func:`replace_region` puts it between the
``<!-- BEGIN MESSAGE TABLE -->`` and ``<!-- END MESSAGE TABLE -->`` markers;
``tools/dbc_table.py --check/--write README.md`` keeps the README in sync.
"""

from __future__ import annotations

from cantools.database.can import Database, Message, Signal

from lcacc_ecu.can import e2e
from lcacc_ecu.can.busload import bus_load, message_loads
from lcacc_ecu.can.dbc import BITRATE, load_database

BEGIN = "<!-- BEGIN MESSAGE TABLE -->"
END = "<!-- END MESSAGE TABLE -->"


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:.10g}"


def _signal(sig: Signal) -> str:
    text = f"`{sig.name}`"
    if sig.multiplexer_ids:
        text += f" (page {'/'.join(str(i) for i in sig.multiplexer_ids)})"
    if sig.choices:
        text += " " + "/".join(str(v) for v in sig.choices.values())
    elif sig.minimum is not None and sig.maximum is not None:
        unit = f" {sig.unit}" if sig.unit else ""
        text += f" {_num(sig.minimum)}..{_num(sig.maximum)}{unit}"
    return text


def _row(m: Message) -> str:
    did = e2e.data_id(m)
    protection = f"P2, ID {did}" if did is not None else "none"
    ordered = sorted(m.signals, key=lambda s: ((s.multiplexer_ids or [-1])[0], s.start))
    signals = [_signal(s) for s in ordered
               if not (e2e.is_protected(m) and e2e.is_e2e_signal(m, s.name))]
    cycle = str(m.cycle_time) if m.cycle_time else "event"
    senders = ", ".join(m.senders)
    return (f"| 0x{m.frame_id:03X} | {m.name} | {senders} | {cycle} | {m.length} | {protection} "
            f"| {'; '.join(signals)} |")


def render_table(db: Database | None = None) -> str:
    """Markdown table of every message, followed by the computed cyclic bus load."""
    db = db or load_database()
    lines = [
        "| ID | Message | Sender | Cycle (ms) | DLC | E2E | Signals (range, unit) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    lines += [_row(m) for m in sorted(db.messages, key=lambda m: m.frame_id)]
    fps = sum(x.frames_per_s for x in message_loads(db))
    lines += [
        "",
        "E2E P2: AUTOSAR E2E profile 2, CRC in byte 0 and a 4-bit alive counter in byte 1 "
        "(signals `CRC`, `COUNTER`, not listed). Cyclic bus load with worst-case bit stuffing: "
        f"{bus_load(db) * 100:.1f} % of {BITRATE // 1000} kbit/s ({_num(fps)} frames/s).",
    ]
    return "\n".join(lines)


def replace_between(text: str, begin: str, end: str, content: str) -> str:
    """``text`` with what stands between the markers ``begin`` and ``end`` replaced by
    ``content`` (the generated-docs regions of every table tool); ValueError if they are off."""
    start, stop = text.find(begin), text.find(end)
    if start < 0 or stop < 0 or stop < start:
        raise ValueError(f"markers {begin} ... {end} not found in order")
    return text[: start + len(begin)] + "\n" + content + "\n" + text[stop:]


def replace_region(text: str, content: str) -> str:
    """``text`` with the message-table region replaced by ``content``."""
    return replace_between(text, BEGIN, END, content)


def region_up_to_date(text: str, db: Database | None = None) -> bool:
    """True when the marked region holds exactly the table rendered from the DBC."""
    return replace_region(text, render_table(db)) == text
