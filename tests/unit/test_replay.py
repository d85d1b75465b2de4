"""hil.logs.replay on a real-time log (a foreign peer's: no answered sync): one ECU cycle per
recorded ECU_CMD, on the frames logged before it."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from hil.logs.replay import ReplayError, diff, read_log, replay
from lcacc_ecu.can.contract import message_id
from lcacc_ecu.core.params import Params

GOLDEN = Path(__file__).resolve().parent.parent / "data" / "golden" / "s1.bus.log.gz"
CMD, STATUS, SYNC = message_id("ECU_CMD"), message_id("ECU_STATUS"), message_id("HIL_SYNC")


def peer_log(seconds: float = 6.0) -> list[can.Message]:
    """The first seconds of s1's inputs as a foreign peer sends them (no HIL_SYNC), stamped
    on a wall clock, with placeholder ECU frames where the ECU answered."""
    out = []
    for m in read_log(GOLDEN):
        if m.timestamp > seconds or m.arbitration_id in (SYNC, STATUS):
            continue
        m.timestamp += 1.7e9 + (0.004 if m.arbitration_id == CMD else 0.0)
        out.append(m)
    return out


def with_answers(frames: list[can.Message], cycles) -> list[can.Message]:
    """``frames`` with each placeholder ECU_CMD replaced by that cycle's replayed answers."""
    out, it = [], iter(cycles)
    for m in frames:
        if m.arbitration_id != CMD:
            out.append(m)
            continue
        c = next(it)
        for name in ("ECU_STATUS", "ECU_CMD"):  # the ECU's order: the command closes the cycle
            r = c.replayed[name]
            out.append(can.Message(timestamp=m.timestamp, arbitration_id=r.arbitration_id,
                                   data=r.data, is_extended_id=False))
    return out


def test_real_time_replay_cuts_cycles_at_the_recorded_commands_and_is_deterministic():
    frames = peer_log()
    first, lockstep = replay(frames, Params())
    assert not lockstep
    assert len(first) == sum(m.arbitration_id == CMD for m in frames)
    assert all(c.replayed.keys() == {"ECU_CMD", "ECU_STATUS"} for c in first)
    recorded = with_answers(frames, first)
    again, _ = replay(recorded, Params())
    result = diff(again)
    assert result["identical"] and result["commands_missing"] == 0
    assert result["commands_identical"] == result["commands_compared"] == 2 * len(first)
    # the cycle times are the log's, from its first frame
    assert again[0].t_s >= 0 and again[-1].t_s <= 6.0 + 0.01


def test_one_changed_recorded_command_is_the_first_divergence():
    frames = peer_log(3.0)
    cycles, _ = replay(frames, Params())
    recorded = with_answers(frames, cycles)
    k = 20
    cmds = [m for m in recorded if m.arbitration_id == CMD]
    data = bytearray(cmds[k].data)
    data[5] ^= 0x01  # A_DES bit 4 (ECU_CMD bit 40): 0.16 m/s^2 off
    cmds[k].data = data
    result = diff(replay(recorded, Params())[0])
    assert not result["identical"]
    assert result["commands_identical"] == result["commands_compared"] - 1
    first = result["first_divergence"]
    assert first["signal"] == "ECU_CMD.A_DES"
    assert abs(first["recorded"] - first["replayed"]) == pytest.approx(0.16)
    assert first["t_s"] == round(cmds[k].timestamp - recorded[0].timestamp, 6)


@pytest.mark.parametrize("suffix", [".blf", ".asc"])
def test_a_truncated_log_is_refused_not_replayed_as_identical(tmp_path, suffix):
    frames = read_log(GOLDEN)[:400]
    whole = tmp_path / f"whole{suffix}"
    with can.Logger(whole) as log:
        for m in frames:
            log.on_message_received(m)
    assert len(read_log(whole)) == len(frames)  # a closed log reads whole
    cut = tmp_path / f"cut{suffix}"
    data = whole.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(ReplayError, match="truncated"):
        read_log(cut)
