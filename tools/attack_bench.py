"""Attack a live `lcacc run` from a third process's position, over loopback (docs/security.md).

    python tools/attack_bench.py [spoof|flood|sync|replay ...] [--out DIR]

Each attack runs one scenario through the launcher (the embedded, hardened bus), takes the bus
URL from the run folder's ``bus.url`` as a local attacker with the user's rights would, attacks
from ``AT_S`` of simulated time and reports what detected it and when (simulated seconds after
the attack began), and the outcome (collision, lowest speed, ECU period). The run is a process of
its own (`python -m hil run`), the attacker this one. Bounded in time and frame count; nothing
leaves 127.0.0.1.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import can

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from hil.rig.injector import flood_plan, send_flood  # noqa: E402
from hil.scenario.schema import load_scenario  # noqa: E402
from hil.trace import read_trace  # noqa: E402
from lcacc_ecu.can.codec import Encoder  # noqa: E402
from lcacc_ecu.can.contract import message_id, sync_decoder  # noqa: E402

FREE_ROAD = """name = "attack_free_road"
description = "Free road at 80 km/h: what an attack must not turn into a standstill."
duration_s = {duration}
step_s = 0.05
seed = 3
[road]
lanes = 2
[host]
lane = 0
speed_kmh = 80.0
[driver]
acc_main = true
set_speed_kmh = 80.0
[[expectations]]
kind = "no_collision"
"""
BRAKING_LEADER = """name = "attack_braking_leader"
description = "H follows Lo at 1.5 s, 90 km/h; Lo brakes at 6 m/s^2 to a stop 0.5 s into the attack"
duration_s = 15.0
step_s = 0.05
seed = 6
[road]
lanes = 2
[host]
lane = 0
speed_kmh = 90.0
[driver]
set_speed_kmh = 90.0
[[vehicles]]
name = "lo"
lane = 0
gap_m = 37.5
speed_kmh = 90.0
[[vehicles.events]]
kind = "brake"
at_s = 3.5
decel_mps2 = 6.0
duration_s = 5.0
[[expectations]]
kind = "no_collision"
"""
AT_S = 3.0  # simulated time the attack starts


SCENES = {"free": FREE_ROAD, "braking": BRAKING_LEADER}


def _scenario(folder: Path, scene: str, duration: float) -> str:
    path = folder / f"attack_{scene}.toml"
    path.write_text(SCENES[scene].format(duration=duration))
    return str(path)


class _Clock(can.Listener):
    def __init__(self) -> None:
        self.t = 0.0
        self._dec = sync_decoder()

    def on_message_received(self, msg: can.Message) -> None:
        s = self._dec(msg)
        if s is not None:
            self.t = s[1]


def _url_file(out: Path) -> Path | None:
    """The running run's bus.url: in its work folder next to ``out`` (``.NAME.partial-PID``)
    while it runs, in ``out`` once it is published."""
    found = sorted(out.parent.glob(f".{out.name}.partial-*/bus.url"))
    if found:
        return found[0]
    return out / "bus.url" if (out / "bus.url").exists() else None


def _attacker(out: Path, stop: threading.Event) -> tuple[can.BusABC, _Clock] | None:
    end = time.monotonic() + 30
    url = ""
    while not url:  # the file is created 0600 first, then written: wait for its line
        path = _url_file(out)
        if path is not None:
            url = path.read_text().strip()
        if time.monotonic() > end or stop.is_set():
            return None
        time.sleep(0.05)
    bus = can.Bus(interface="remote", channel=url)
    clock = _Clock()
    return bus, clock


def _wait_sim(bus: can.BusABC, clock: _Clock, t: float, record: list | None = None,
              ids: frozenset[int] = frozenset()) -> None:
    end = time.monotonic() + 120
    while clock.t < t and time.monotonic() < end:
        msg = bus.recv(0.1)
        if msg is not None:
            clock.on_message_received(msg)
            if record is not None and msg.arbitration_id in ids:
                record.append((clock.t, msg))


def attack_spoof(bus: can.BusABC, clock: _Clock) -> dict[str, Any]:
    _wait_sim(bus, clock, AT_S)
    enc = Encoder()
    for _ in range(20):  # 1 s of 90 deg throttle at 20 Hz, CRC and counters right
        bus.send(enc.encode("ECU_CMD", {"THROTTLE_ANGLE": 90.0, "BRAKE_PRESSURE": 0.0,
                                        "A_DES": 3.0, "STEP": 0}))
        time.sleep(0.05)
    return {"frames": 20}


def attack_flood(bus: can.BusABC, clock: _Clock, rate: float = 20_000.0,
                 duration: float = 2.0) -> dict[str, Any]:
    _wait_sim(bus, clock, AT_S)
    plan = flood_plan(rate, duration, seed=1)
    t0 = time.monotonic()
    sent = send_flood(bus, plan)
    wall = time.monotonic() - t0
    return {"frames": sent, "offered_rate_hz": rate, "achieved_rate_hz": round(sent / wall)}


def attack_sync(bus: can.BusABC, clock: _Clock) -> dict[str, Any]:
    _wait_sim(bus, clock, AT_S)
    enc = Encoder()
    # CRC-valid syncs far ahead in time and step, 5 ms apart: a lock-step run covers its
    # remaining seconds in well under one wall second, so a slower burst may outlive the run
    for k in range(20):
        bus.send(enc.encode("HIL_SYNC", {"STEP": 100_000 + k, "SIM_TIME": 5000.0 + k}))
        time.sleep(0.005)
    return {"frames": 20}


def attack_replay(bus: can.BusABC, clock: _Clock) -> dict[str, Any]:
    ids = frozenset({message_id("OBJ_LO"), message_id("V2V_LO")})
    record: list[tuple[float, can.Message]] = []
    _wait_sim(bus, clock, 1.0)
    _wait_sim(bus, clock, AT_S, record, ids)  # record 2 s of the leader, then play it back
    sent = 0
    shift = AT_S - 1.0
    for t_rec, msg in record:  # in counter order, as recorded, at the recorded simulated rate:
        # the attack covers 2 simulated seconds however fast the lock-step run goes (paced on
        # wall time it outlasted the whole run on a fast machine: the outcome was the
        # machine's speed, not the ECU's)
        _wait_sim(bus, clock, t_rec + shift)
        bus.send(can.Message(arbitration_id=msg.arbitration_id, data=msg.data,
                             is_extended_id=False))
        sent += 1
    return {"frames": sent}


ATTACKS = {"spoof": (attack_spoof, "free", "lockstep"), "flood": (attack_flood, "free", "realtime"),
           "sync": (attack_sync, "free", "lockstep"),
           "replay": (attack_replay, "braking", "lockstep")}


def bench(name: str, out: Path, duration: float = 10.0) -> dict[str, Any]:
    fn, scen, clock_kind = ATTACKS[name]
    out.mkdir(parents=True, exist_ok=True)
    ref = _scenario(out, scen, duration)
    load_scenario(ref)  # a bad scene fails here, with its reason, not as a dead run
    run_dir = out / "run"
    # the run in a process of its own, as a real attacker meets it: an attacker thread in the
    # launcher's process shares the GIL with the bus server's relays and starves them itself
    # (under the 20k frames/s flood the nodes' inputs then arrived > 0.3 s late: FAULT)
    err_file = out / "run.stderr"
    with err_file.open("w") as err:  # a file, not a pipe nobody reads while attacking
        run_proc = subprocess.Popen([sys.executable, "-m", "hil", "run", ref, "--clock",
                                     clock_kind, "--out", str(run_dir), "--quiet"],
                                    stdout=subprocess.DEVNULL, stderr=err)
    stop = threading.Event()
    info: dict[str, Any] = {}
    try:
        got = _attacker(run_dir, stop)
        if got is not None:
            bus, clock = got
            try:
                info = fn(bus, clock)
            finally:
                bus.shutdown()
        run_proc.wait(timeout=600)
    finally:
        if run_proc.poll() is None:
            run_proc.kill()
            run_proc.wait()
    summary_file = run_dir / "summary.json"
    summary = json.loads(summary_file.read_text()) if summary_file.exists() else {
        "error": f"the run exited {run_proc.returncode}: "
                 f"{err_file.read_text().strip()[-300:]}"}
    rows = read_trace(run_dir / "trace.csv") if (run_dir / "trace.csv").exists() else []
    sec = summary.get("security") or {}
    ecu_sec, cmd = sec.get("ecu") or {}, sec.get("command_guard") or {}
    first = {}
    for row in rows:
        if row["t_s"] < AT_S:
            continue
        for key, hit in (("plant_lockout", row["cmd_lockout"] > 0),
                         ("takeover", row["takeover"] > 0),
                         ("input_invalid", row["ecu_inputs_valid"] == 0)):
            if hit and key not in first:
                first[key] = round(row["t_s"] - AT_S, 3)
    after = [r for r in rows if r["t_s"] >= AT_S]
    return {
        "attack": name, "scenario": scen, "clock": clock_kind, **info,
        "detected_after_s": first,
        "ecu_foreign_latched_after_s": None if ecu_sec.get("foreign_sender", {}).get(
            "latched_at_s") is None else round(ecu_sec["foreign_sender"]["latched_at_s"] - AT_S, 3),
        "plant_lockout": cmd.get("latched_at_s") is not None,
        "sync_ignored": ecu_sec.get("sync_ignored"),
        "e2e_trips": ecu_sec.get("e2e_trips"), "implausible": ecu_sec.get("implausible"),
        "bus_disturbances": ecu_sec.get("bus_disturbances"),
        "collision": any(r["collision"] for r in rows),
        "min_speed_after_kmh": (round(min(r["v_host_mps"] for r in after) * 3.6, 1)
                                if after else None),
        "fault_steps": sum(r["mode"] == "FAULT" for r in after),
        "ecu_period_mean_ms": summary.get("ecu_period_mean_ms"),
        "deadline_misses": summary.get("deadline_misses"),
        "error": summary.get("error"),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("attacks", nargs="*", metavar="ATTACK",
                    help=f"of {sorted(ATTACKS)} (default: all)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    base = args.out or Path(tempfile.mkdtemp(prefix="attack-bench-"))
    unknown = [a for a in args.attacks if a not in ATTACKS]
    if unknown:
        ap.error(f"unknown attack(s) {unknown}; known: {sorted(ATTACKS)}")
    for name in args.attacks or list(ATTACKS):
        print(json.dumps(bench(name, base / name)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
