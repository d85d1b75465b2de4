"""Benchmark: receive throughput (supervision + decode) of the ECU's consumed messages.

    python -m lcacc_ecu.can.bench [--frames N] [--json]

One core, no bus: a realistic stream of every message in ``ECU_CONSUMED`` (16 cycles, so the
alive counters wrap exactly) is generated once, then fed through ``Supervisor.feed`` (DLC,
E2E CRC, counter, decode, range check, scaling) in a loop, advancing the time one cycle per
round. Target >= 20,000 frames/s, four times a fully loaded 500 kbit/s bus.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence

import can

from lcacc_ecu.can.contract import ECU_CONSUMED, Contract
from lcacc_ecu.can.supervision import Supervisor
from lcacc_ecu.core.types import (
    DriverInputs,
    HostState,
    Lane,
    LaneCamera,
    ObjectTrack,
    Role,
    TurnSignal,
)

TARGET_FPS = 20_000
_CYCLE_S = 0.05


def _one_cycle(contract: Contract, k: int) -> list[can.Message]:
    """One cycle of every ECU-consumed message with plausible, slowly varying values."""
    tracks = {
        role: ObjectTrack(present=True, gap_m=30.0 + 10 * role + 0.1 * k,
                          rel_speed_mps=-1.5 + 0.01 * k, speed_mps=21.0, accel_mps2=-0.3,
                          lane=Lane.OWN if role in (Role.LO, Role.RO) else Lane.LEFT,
                          object_id=10 + role)
        for role in Role
    }
    frames = contract.encode_tracks(tracks)
    frames += [
        contract.encode_host(HostState(speed_mps=22.2 + 0.01 * k, accel_mps2=0.2,
                                       engine_speed_rpm=2100.0, gear=5)),
        contract.encode_camera(LaneCamera(lat_offset_m=0.01 * k, lane_width_m=3.5,
                                          lane_index=1)),
        contract.encode_driver(DriverInputs(turn_signal=TurnSignal.LEFT, acc_main=True,
                                            set_speed_mps=25.0, time_gap_s=1.5, style=1.0)),
        contract.encode_sync(k, k * _CYCLE_S),
    ]
    return frames


def run_decode_bench(frames: int = 200_000) -> dict[str, float | int | bool]:
    """Feed ``frames`` frames through a fresh ECU supervisor; report frames/s on one core."""
    contract = Contract()
    cycles = [_one_cycle(contract, k) for k in range(16)]
    per_cycle = len(cycles[0])
    sup = Supervisor(ECU_CONSUMED)
    feed = sup.feed
    accepted = 0
    done = 0
    k = 0
    start = time.perf_counter()
    while done < frames:
        now = k * _CYCLE_S
        for msg in cycles[k % 16][: frames - done]:
            accepted += feed(msg, now)
        done += min(per_cycle, frames - done)
        k += 1
    elapsed = time.perf_counter() - start
    fps = done / elapsed if elapsed > 0 else float("inf")
    return {
        "frames": done,
        "accepted": accepted,
        "messages": len(ECU_CONSUMED),
        "seconds": elapsed,
        "frames_per_s": fps,
        "us_per_frame": 1e6 / fps,
        "target_frames_per_s": TARGET_FPS,
        "meets_target": fps >= TARGET_FPS,
    }


def main(argv: Sequence[str] | None = None) -> int:
    """CLI: human-readable or ``--json`` result; exit 0 either way (it is a measurement)."""
    parser = argparse.ArgumentParser(description="receive supervision + decode throughput")
    parser.add_argument("--frames", type=int, default=200_000)
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args(argv)
    result = run_decode_bench(args.frames)
    if args.json:
        print(json.dumps(result))
    else:
        print(f"{result['frames']} frames of {result['messages']} ECU-consumed messages, "
              f"{result['accepted']} accepted, in {result['seconds']:.2f} s: "
              f"{result['frames_per_s']:,.0f} frames/s ({result['us_per_frame']:.1f} us/frame; "
              f"target {TARGET_FPS:,})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
