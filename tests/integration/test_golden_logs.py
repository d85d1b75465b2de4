"""The s1/s2 reference bus logs replay bit-exactly through the current ECU.

tests/data/golden/NAME.bus.log.gz holds what the ECU consumed in a lock-step run of NAME and
the ECU_CMD/ECU_STATUS it answered (candump format, simulated time). A fresh ECU fed the
inputs must answer every cycle with the same signals: an open-loop pin of the ECU alone, next
to the closed-loop trace pin (test_golden_traces.py). A deliberate behaviour change re-blesses
both with ``python tools/update_golden.py`` and puts its diff summary in the commit message.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.logs.replay import replay_log
from lcacc_ecu.core.params import Params

GOLDEN = Path(__file__).resolve().parent.parent / "data" / "golden"
STEPS = {"s1": 700, "s2": 1900}


@pytest.mark.parametrize("name", ["s1", "s2"])
def test_reference_log_replays_bit_exactly(name):
    result = replay_log(GOLDEN / f"{name}.bus.log.gz", Params())
    assert result["lockstep"]
    assert result["cycles"] == STEPS[name]
    assert result["commands_compared"] == 2 * STEPS[name]
    assert result["first_divergence"] is None, result["first_divergence"]
    assert result["commands_identical"] == result["commands_compared"]
