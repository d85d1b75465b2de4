"""docs/can.md's worked example frames, generated from the DBC and the E2E code (never typed).

One frame per message kind with its physical values, the raw field values, the bytes the
CRC runs over and the finished frame in cansend syntax, so a peer can be implemented and
checked from the page alone. :func:`render_examples` gives the markdown;
``tools/can_examples.py --check/--write docs/can.md`` keeps the page's region in sync.
"""

from __future__ import annotations

from cantools.database.can import Database

from lcacc_ecu.can import e2e
from lcacc_ecu.can.codec import signals_of
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.can.names import field_name, signal_name
from lcacc_ecu.can.table import replace_between

BEGIN = "<!-- BEGIN CAN EXAMPLES -->"
END = "<!-- END CAN EXAMPLES -->"

#: (message, physical values by field without CRC, what the example shows); COUNTER is one.
EXAMPLES: tuple[tuple[str, dict[str, float], str], ...] = (
    ("OBJ_LO", dict(COUNTER=3, PRESENT=1, LANE=0, GAP=42.5, REL_SPEED=-1.25, OBJECT_ID=7),
     "radar object (OBJ_LD/RO/RD alike, data IDs 0x21-0x23)"),
    ("V2V_LO", dict(COUNTER=3, SPEED=23.61, ACCEL=-0.4, OBJECT_ID=7, AGE=0.05, GAP=43.0),
     "V2V data of the same object (V2V_LD/RO/RD alike, data IDs 0x29-0x2B)"),
    ("HOST_STATE", dict(COUNTER=9, SPEED=24.86, ACCEL=0.12, ENGINE_SPEED=2150.0, GEAR=6),
     "host state"),
    ("LANE_CAMERA", dict(COUNTER=9, LAT_OFFSET=-0.125, LANE_WIDTH=3.5, LANE_INDEX=1),
     "lane camera"),
    ("DRIVER_INPUTS", dict(COUNTER=9, TURN_SIGNAL=1, ACC_MAIN=1, BRAKE_PEDAL=0, GAS_PEDAL=0,
                           SET_SPEED=25.0, TIME_GAP=1.4, STYLE=1.0),
     "driver inputs: left turn signal, ACC on at 90 km/h"),
    ("HIL_SYNC", dict(COUNTER=5, STEP=141, SIM_TIME=7.05), "lock-step sync of step 141"),
    ("ECU_CMD", dict(COUNTER=12, THROTTLE_ANGLE=0.0, BRAKE_PRESSURE=380000.0, A_DES=-0.62,
                     STEP=141), "the ECU's answer to that sync"),
    ("ECU_STATUS", dict(COUNTER=12, MODE=3, WARNING=0, WARNING_MASK=0, SOLVER_STATUS=0,
                        VALID=1, COOP=1, LAMBDA_LO=0.6, LAMBDA_LD=0.4, LANE_PROGRESS=0.25,
                        DEGRADED=0, TAKEOVER=0, TIME_GAP=1.4),
     "status: LCACC, a quarter into the change"),
    ("ECU_WEIGHTS", dict(COUNTER=12, PLAN=1, PROFILE=0, W_LO=0.6, W_LD=0.4, W_CC=0.0),
     "the weights the MPC used: the following plan, product profile"),
    ("ECU_AEB", dict(COUNTER=12, AEB_STAGE=2, AEB_DEMAND=4.55, AEB_NEED=3.5, AEB_TTC=2.9),
     "emergency braking: partial, 1.3 x the need of 3.5 m/s^2"),
    ("ECU_DIAG", dict(COUNTER=1, PAGE=1, REJ_CRC=2, REJ_COUNTER=1, REJ_DLC=0, REJ_RANGE=0,
                      REJ_TIMEOUT=0, REJ_UNKNOWN=4),
     "diagnostics page 1 (REJECTS); pages 0-4 go back to back, each with the next counter"),
    ("HIL_INJECT", dict(COUNTER=0, COMMAND=1, FAULT_KIND=0, TARGET_ID=0, DURATION=0.0,
                        VALUE=30.56), "rig command: set speed 110 km/h"),
)


def example_frame(name: str, values: dict[str, float], db: Database | None = None) -> bytes:
    """The frame ``values`` make: encoded by the DBC, then the profile 2 CRC in byte 0."""
    msg = (db or load_database()).get_message_by_name(name)
    signals = {signal_name(msg, k): v for k, v in {e2e.CRC_SIGNAL: 0, **values}.items()}
    payload = msg.encode(signals, strict=True)
    return e2e.protect(payload, msg)


def _fmt(v: float) -> str:
    return f"{v:g}"


def render_examples(db: Database | None = None) -> str:
    """The markdown of every example: values, raw fields, CRC input, frame."""
    db = db or load_database()
    out: list[str] = []
    for name, values, what in EXAMPLES:
        msg = db.get_message_by_name(name)
        frame = example_frame(name, values, db)
        data_id = e2e.data_id(msg)
        assert data_id is not None
        raw = signals_of(msg, frame, decode_choices=False, scaling=False)
        fields = ", ".join(f"{s.name} {_fmt(values[field_name(msg, s.name)])}"
                           + (f" {s.unit}" if s.unit else "")
                           + (f" (raw {raw[s.name]})" if s.scale != 1 or s.offset else "")
                           for s in msg.signals if field_name(msg, s.name) in values)
        crc_in = frame[1:] + bytes([data_id])
        out += [
            f"**{name}** (0x{msg.frame_id:03X}, data ID 0x{data_id:02X}): {what}.",
            f"{fields}.",
            f"CRC-8H2F over `{crc_in.hex(' ').upper()}` (bytes 1..7, data ID) = "
            f"0x{frame[0]:02X}. Frame: `{msg.frame_id:03X}#{frame.hex().upper()}`",
            "",
        ]
    return "\n".join(out).rstrip()


def replace_region(text: str, content: str) -> str:
    return replace_between(text, BEGIN, END, content)


def region_up_to_date(text: str, db: Database | None = None) -> bool:
    return replace_region(text, render_examples(db)) == text
