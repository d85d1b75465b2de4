"""Two OS processes exchange 1000 frames on a real vcan0 through python-can's socketcan
interface; receivers with `can_filters` see only their IDs because the kernel filters."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from vcan_peer import frame

PEER = Path(__file__).resolve().parent / "vcan_peer.py"
COUNT = 1000
# Receiver name -> (python-can can_filters, read the raw socket?)
RECEIVERS: dict[str, tuple[list[dict] | None, bool]] = {
    "all": (None, False),
    "std_0x100": ([{"can_id": 0x100, "can_mask": 0x7FF, "extended": False}], True),
    "ext_0x1000100": ([{"can_id": 0x1000100, "can_mask": 0x1FFFFFFF, "extended": True}], True),
    # Without "extended" the IDE bit is not compared: 0x100 and 0x1000100 (low bits 0x100) pass.
    "mask_0x100_any": ([{"can_id": 0x100, "can_mask": 0x7FF}], True),
}


def start_receiver(channel: str, filters: list[dict] | None, raw: bool) -> subprocess.Popen:
    """A receiving process, returned once it said "ready" (its filters are installed)."""
    cmd = [sys.executable, str(PEER), "recv", "--channel", channel]
    if filters is not None:
        cmd += ["--filters", json.dumps(filters)]
    if raw:
        cmd.append("--raw")
    proc = subprocess.Popen(
        cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    line = proc.stdout.readline()
    if line.strip() != "ready":
        proc.kill()
        _, err = proc.communicate()
        pytest.fail(f"receiver did not start: {line!r} {err}")
    return proc


@pytest.fixture(scope="module")
def received(vcan0: str) -> dict[str, list[tuple[int, bool, str]]]:
    """Run the exchange once: receivers up, the sender process sends COUNT frames and exits,
    then each receiver drains its socket and reports what it got."""
    procs = {name: start_receiver(vcan0, *spec) for name, spec in RECEIVERS.items()}
    try:
        sender = subprocess.run(
            [sys.executable, str(PEER), "send", "--channel", vcan0, "--count", str(COUNT)],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
        assert sender.returncode == 0, sender.stderr
        results = {}
        for name, proc in procs.items():
            out, err = proc.communicate(input="", timeout=120)
            assert proc.returncode == 0, f"{name}: {err}"
            results[name] = [tuple(json.loads(line)) for line in out.splitlines()]
        return results
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def seqs(frames: list[tuple[int, bool, str]]) -> list[int]:
    """Sequence numbers (first two data bytes) of received frames."""
    return [int(data[:4], 16) for _, _, data in frames]


def test_all_frames_arrive_in_order_and_intact(received):
    frames = received["all"]
    assert len(frames) == COUNT
    assert seqs(frames) == list(range(COUNT))
    # Hand values: seq 0 -> 0x100, dlc 2; seq 3 -> extended 0x1000100, dlc 5, 00 03 03 04 05;
    # seq 999 -> 999 % 4 = 3 (extended), dlc 2 + 999 % 7 = 7, 03 e7 then 999..1003 & 0xFF.
    assert frames[0] == (0x100, False, "0000")
    assert frames[1] == (0x101, False, "000101")
    assert frames[3] == (0x1000100, True, "0003030405")
    assert frames[999] == (0x1000100, True, "03e7e7e8e9eaeb")
    assert frames == [(i, e, d.hex()) for i, e, d in map(frame, range(COUNT))]


def test_standard_id_filter_passes_only_0x100(received):
    frames = received["std_0x100"]
    assert seqs(frames) == list(range(0, COUNT, 4))
    assert {(can_id, ext) for can_id, ext, _ in frames} == {(0x100, False)}


def test_extended_id_filter_passes_only_0x1000100(received):
    frames = received["ext_0x1000100"]
    assert seqs(frames) == list(range(3, COUNT, 4))
    assert {(can_id, ext) for can_id, ext, _ in frames} == {(0x1000100, True)}


def test_filter_without_ide_bit_matches_both_frame_formats(received):
    frames = received["mask_0x100_any"]
    assert seqs(frames) == [s for s in range(COUNT) if s % 4 in (0, 3)]
    assert {(can_id, ext) for can_id, ext, _ in frames} == {(0x100, False), (0x1000100, True)}
