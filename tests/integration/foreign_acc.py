"""A foreign ECU for the external-device tests: a plain PID ACC written from the DBC alone.

It shares no code with lcacc_ecu - only the DBC file (read with plain cantools) and the E2E
layout of docs/can.md (CRC-8H2F over bytes 1..7 and the message's ``E2EDataID`` attribute, the
alive counter in byte 1) - as a supplier's device would be built. It follows the host's
leader at the driver's time gap (gap = tau v, at least 5 m) with a PD law on the gap error and
the relative speed, cruises at the set speed otherwise, and turns the acceleration it wants
into throttle or brake with a PI loop on the measured acceleration.

Faults for the judge to find (times from the first HIL_SYNC, the plant's first step):
``--silent-at T`` stops sending at T s, ``--bad-crc-at T`` corrupts the CRC of every ECU_CMD
for 1 s from T, ``--never-engage`` stays OFF. ``--lockstep`` answers each HIL_SYNC (echoing the
step) instead of keeping its own 20 Hz, and announces itself every 0.2 s while no sync comes
(the plant starts once it sees an ECU_CMD).

    python foreign_acc.py --dbc dbc/lcacc.dbc -i remote --channel-file DIR/bus.url
"""

from __future__ import annotations

import argparse
import os
import signal
import time

import can
import cantools

MODE_OFF, MODE_CC, MODE_ACC = 0, 1, 2
PERIOD_S = 0.05
STANDSTILL_GAP_M = 5.0
KP_GAP, KD_REL, KP_SPEED = 0.2, 0.8, 0.35
A_MIN, A_MAX = -3.5, 1.5
BRAKE_PA_PER_MPS2 = 1.07e6  # the plant's brakes, estimated from a recorded drive
BRAKE_ON_MPS2, BRAKE_OFF_MPS2 = -0.4, -0.1
THROTTLE_DEG_PER_MPS2, KI_ACCEL = 12.0, 6.0
THROTTLE_DEG_PER_MPS = 0.9  # feed-forward: the throttle that holds a speed on a level road


def crc8h2f(data: bytes) -> int:
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


class Protected:
    """Encodes one message with its alive counter and CRC (docs/can.md, E2E)."""

    def __init__(self, db: cantools.database.Database, name: str) -> None:
        self.msg = db.get_message_by_name(name)
        self.data_id = int(self.msg.dbc.attributes["E2EDataID"].value)
        self.counter = 0

    def frame(self, values: dict[str, float], bad_crc: bool = False) -> can.Message:
        name = self.msg.name
        full = {f"{name}_CRC": 0, f"{name}_COUNTER": self.counter, **values}
        data = bytearray(self.msg.encode(full, scaling=True, strict=False))
        data[0] = crc8h2f(bytes(data[1:]) + bytes([self.data_id])) ^ (0x55 if bad_crc else 0)
        self.counter = (self.counter + 1) % 16
        return can.Message(arbitration_id=self.msg.frame_id, data=bytes(data),
                           is_extended_id=False)


class PidAcc:
    """Gap/speed law -> wanted acceleration -> throttle or brake."""

    def __init__(self) -> None:
        self.inputs: dict[str, dict[str, float]] = {}
        self.integral = 0.0
        self.braking = False

    def feed(self, name: str, values: dict[str, float]) -> None:
        self.inputs[name] = values

    def step(self, engaged: bool) -> tuple[float, float, float, int]:
        host = self.inputs.get("HOST_STATE", {})
        driver = self.inputs.get("DRIVER_INPUTS", {})
        lo = self.inputs.get("OBJ_LO", {})
        v = host.get("HOST_STATE_SPEED", 0.0)
        if not engaged or not driver.get("ACC_MAIN") or driver.get("BRAKE_PEDAL"):
            self.integral = 0.0
            return 0.0, 0.0, 0.0, MODE_OFF
        tau = driver.get("DRIVER_INPUTS_TIME_GAP", 1.8)
        a_cruise = KP_SPEED * (driver.get("SET_SPEED", v) - v)
        mode = MODE_CC
        a_want = a_cruise
        if lo.get("OBJ_LO_PRESENT"):
            gap, rel = lo["OBJ_LO_GAP"], lo["OBJ_LO_REL_SPEED"]
            a_follow = KP_GAP * (gap - max(tau * v, STANDSTILL_GAP_M)) + KD_REL * rel
            if a_follow < a_cruise:
                a_want, mode = a_follow, MODE_ACC
        a_want = min(A_MAX, max(A_MIN, a_want))
        self.integral += KI_ACCEL * (a_want - host.get("HOST_STATE_ACCEL", 0.0)) * PERIOD_S
        self.integral = min(40.0, max(-40.0, self.integral))
        effort = THROTTLE_DEG_PER_MPS * v + THROTTLE_DEG_PER_MPS2 * a_want + self.integral
        # brakes only when closing the throttle is not enough; a hysteresis against chatter
        if self.braking and a_want > BRAKE_OFF_MPS2:
            self.braking = False
        elif not self.braking and a_want < BRAKE_ON_MPS2 and effort <= 0.0:
            self.braking = True
        if self.braking:
            self.integral = 0.0
            return 0.0, min(2e7, -a_want * BRAKE_PA_PER_MPS2), a_want, mode
        return min(90.0, max(0.0, effort)), 0.0, a_want, mode


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dbc", required=True)
    ap.add_argument("-i", "--interface", required=True)
    ap.add_argument("--channel-file", required=True)
    ap.add_argument("--silent-at", type=float, default=None)
    ap.add_argument("--bad-crc-at", type=float, default=None)
    ap.add_argument("--never-engage", action="store_true")
    ap.add_argument("--lockstep", action="store_true")
    args = ap.parse_args()
    db = cantools.database.load_file(args.dbc)
    with open(args.channel_file) as fh:
        channel = fh.read().strip()
    bus = can.Bus(interface=args.interface, channel=channel)
    stopping = []
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(1))
    wanted = {db.get_message_by_name(n).frame_id: n
              for n in ("HOST_STATE", "DRIVER_INPUTS", "OBJ_LO", "HIL_SYNC")}
    cmd, status = Protected(db, "ECU_CMD"), Protected(db, "ECU_STATUS")
    acc = PidAcc()
    first_sync: float | None = None  # the faults' times count from the plant's first step
    deadline = time.monotonic()
    step = 0
    try:
        while not stopping:
            sync_seen = False
            if args.lockstep:
                msg = bus.recv(timeout=0.2)
                frames = [msg] if msg is not None else []
            else:
                deadline += PERIOD_S
                frames = []
                while (left := deadline - time.monotonic()) > 0:
                    msg = bus.recv(timeout=left)
                    if msg is not None:
                        frames.append(msg)
            for msg in frames:
                name = wanted.get(msg.arbitration_id)
                if name is None:
                    continue
                values = db.decode_message(msg.arbitration_id, msg.data, decode_choices=False)
                if name == "HIL_SYNC":  # real time: only the faults' clock starts with it
                    sync_seen = True
                    if args.lockstep:
                        step = int(values["HIL_SYNC_STEP"])
                else:
                    acc.feed(name, values)
            if args.lockstep and not sync_seen and frames:
                continue  # lock-step: answer syncs only; a silent bus gets an announcement
            if sync_seen and first_sync is None:
                first_sync = time.monotonic()
            now = 0.0 if first_sync is None else time.monotonic() - first_sync
            if args.silent_at is not None and now >= args.silent_at:
                continue
            bad = args.bad_crc_at is not None and args.bad_crc_at <= now < args.bad_crc_at + 1
            throttle, brake, a_want, mode = acc.step(engaged=not args.never_engage)
            driver = acc.inputs.get("DRIVER_INPUTS", {})
            bus.send(cmd.frame({"THROTTLE_ANGLE": throttle, "BRAKE_PRESSURE": brake,
                                "A_DES": a_want, "ECU_CMD_STEP": step & 0xFFFF}, bad_crc=bad))
            bus.send(status.frame({
                "MODE": mode, "WARNING": 0, "WARNING_MASK": 0, "SOLVER_STATUS": 0, "VALID": 1,
                "COOP": 0, "LAMBDA_LO": 0, "LAMBDA_LD": 0, "LANE_PROGRESS": 0, "DEGRADED": 0,
                "TAKEOVER": 0,
                "ECU_STATUS_TIME_GAP": min(2.2, max(0.8, driver.get("DRIVER_INPUTS_TIME_GAP",
                                                                   1.8)))}))
            step += 0 if args.lockstep else 1
    finally:
        bus.shutdown()
        os._exit(0)  # python-can-remote's threads: leave at once when told to stop


if __name__ == "__main__":
    main()
