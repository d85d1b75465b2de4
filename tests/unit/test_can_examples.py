"""docs/can.md is enough to implement a peer: its CRC code and worked frames are right."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from lcacc_ecu.can import e2e
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.can.examples import EXAMPLES, example_frame, region_up_to_date
from lcacc_ecu.can.names import field_name

REPO = Path(__file__).resolve().parents[2]
PAGE = REPO / "docs" / "can.md"


def doc_code() -> dict:
    """The reference implementation on the page, executed."""
    text = PAGE.read_text()
    code = re.search(r"reference implementation.*?```python\n(.*?)```", text, re.S)
    assert code, "docs/can.md lost its reference implementation"
    scope: dict = {}
    exec(code.group(1), scope)
    return scope


def test_the_pages_crc_has_the_documented_check_value():
    assert doc_code()["crc8h2f"](b"123456789") == 0xDF


@pytest.mark.parametrize(("name", "values", "what"), EXAMPLES, ids=[e[0] for e in EXAMPLES])
def test_every_example_frame_is_what_the_nodes_send_and_check(name, values, what):
    db = load_database()
    msg = db.get_message_by_name(name)
    frame = example_frame(name, values, db)
    protect = doc_code()["protect"]
    assert protect(frame, e2e.data_id(msg)) == frame  # the page's code agrees with cantools
    assert e2e.crc_ok(frame, msg)
    decoded = {field_name(msg, k): v for k, v in msg.decode(frame, decode_choices=False).items()}
    assert decoded == pytest.approx({**values, "CRC": frame[0]}, abs=1e-9)
    line = f"`{msg.frame_id:03X}#{frame.hex().upper()}`"
    assert line in PAGE.read_text()


def test_the_region_is_up_to_date_and_the_tool_checks_it():
    assert region_up_to_date(PAGE.read_text())
    tool = subprocess.run([sys.executable, str(REPO / "tools" / "can_examples.py"), "--check",
                           str(PAGE)], capture_output=True, text=True, cwd=REPO)
    assert tool.returncode == 0, tool.stderr
