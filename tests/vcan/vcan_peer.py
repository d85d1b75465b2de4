"""One OS process on a SocketCAN channel, for the vcan tests (python-can `socketcan`).

    python vcan_peer.py send --channel vcan0 --count 1000
    python vcan_peer.py recv --channel vcan0 [--filters JSON] [--raw]

`send` puts the numbered sequence `frame(0..count-1)` on the bus. `recv` opens the bus (with
python-can `can_filters`, which the socketcan interface installs in the kernel), prints
"ready", collects frames until its stdin closes and the bus has then been quiet for a moment,
and prints them as JSON lines [can_id, is_extended, data_hex]. With --raw it reads the bus's
raw socket instead of `Bus.recv`, so anything the kernel lets through is seen: no user-space
filtering can hide a frame.
"""

from __future__ import annotations

import argparse
import json
import select
import socket
import struct
import sys
import time

import can

# The ID cycle of the sequence: three standard IDs and one extended ID whose low 11 bits are
# 0x100, so a filter that forgets the IDE bit is visible.
IDS: tuple[tuple[int, bool], ...] = (
    (0x100, False),
    (0x101, False),
    (0x2A0, False),
    (0x1000100, True),
)
CAN_EFF_FLAG = 0x80000000
CAN_FRAME = struct.Struct("=IB3x8s")  # struct can_frame
RCVBUF_BYTES = 1 << 20  # receive queue (capped by net.core.rmem_max): bursts are not dropped
QUIET_S = 0.3  # after stdin closes: stop once no frame came for this long
DEADLINE_S = 60.0  # never run longer than this, whatever happens


def frame(seq: int) -> tuple[int, bool, bytes]:
    """Frame number seq: (id, extended, data); data = seq (2 bytes BE) then seq+i bytes."""
    can_id, extended = IDS[seq % len(IDS)]
    dlc = 2 + seq % 7
    data = seq.to_bytes(2, "big") + bytes((seq + i) & 0xFF for i in range(dlc - 2))
    return can_id, extended, data


def send(channel: str, count: int, burst: int) -> None:
    """Send frame(0..count-1), pausing 1 ms every `burst` frames: with burst 10 at most about
    10 000 frames/s, the most a fully loaded 1 Mbit/s bus carries (vcan itself has no rate)."""
    with can.Bus(interface="socketcan", channel=channel) as bus:
        for seq in range(count):
            can_id, extended, data = frame(seq)
            bus.send(can.Message(arbitration_id=can_id, is_extended_id=extended, data=data))
            if burst and (seq + 1) % burst == 0:
                time.sleep(0.001)


def read_one(bus: can.BusABC, raw: bool) -> tuple[int, bool, str] | None:
    """One received frame as (id, extended, data hex), through Bus.recv or the raw socket."""
    if raw:
        can_id, dlc, data = CAN_FRAME.unpack(bus.socket.recv(CAN_FRAME.size))
        extended = bool(can_id & CAN_EFF_FLAG)
        return can_id & (0x1FFFFFFF if extended else 0x7FF), extended, data[:dlc].hex()
    msg = bus.recv(timeout=0)
    if msg is None:
        return None
    return msg.arbitration_id, msg.is_extended_id, bytes(msg.data).hex()


def receive(channel: str, filters: list[dict] | None, raw: bool) -> list[tuple[int, bool, str]]:
    """Collect frames until stdin is closed and the bus was then quiet for QUIET_S."""
    got: list[tuple[int, bool, str]] = []
    with can.Bus(interface="socketcan", channel=channel, can_filters=filters) as bus:
        bus.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        print("ready", flush=True)
        stdin_open = True
        deadline = time.monotonic() + DEADLINE_S
        while time.monotonic() < deadline:
            watch = [bus.socket, sys.stdin] if stdin_open else [bus.socket]
            ready, _, _ = select.select(watch, [], [], None if stdin_open else QUIET_S)
            if not ready:
                break  # stdin closed and the bus quiet: done
            if sys.stdin in ready and not sys.stdin.readline():
                stdin_open = False
            if bus.socket in ready:
                item = read_one(bus, raw)
                if item is not None:
                    got.append(item)
    return got


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("role", choices=("send", "recv"))
    parser.add_argument("--channel", default="vcan0")
    parser.add_argument("--count", type=int, default=1000)
    parser.add_argument("--burst", type=int, default=10)
    parser.add_argument("--filters", type=json.loads, default=None)
    parser.add_argument("--raw", action="store_true")
    args = parser.parse_args()
    if args.role == "send":
        send(args.channel, args.count, args.burst)
        return
    for item in receive(args.channel, args.filters, args.raw):
        print(json.dumps(item))


if __name__ == "__main__":
    main()
