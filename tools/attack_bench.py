"""Attack a live `lcacc run` from a third process's position, over loopback (docs/security.md).

    python tools/attack_bench.py [spoof|flood|sync|replay|forge ...] [--secoc] [--out DIR]
    python tools/attack_bench.py --write docs/security.md   # the measured table, regenerated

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
import math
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

from hil.scenario.schema import load_scenario  # noqa: E402
from hil.third_node.injector import flood_plan, send_flood  # noqa: E402
from hil.trace import read_trace  # noqa: E402
from lcacc_ecu.can import secoc  # noqa: E402
from lcacc_ecu.can.codec import Encoder  # noqa: E402
from lcacc_ecu.can.contract import (  # noqa: E402
    Contract,
    FaultKind,
    InjectCommand,
    message_id,
    sync_decoder,
)
from lcacc_ecu.can.dbc import load_database  # noqa: E402
from lcacc_ecu.can.secoc import SecOc  # noqa: E402
from lcacc_ecu.can.table import replace_between  # noqa: E402
from lcacc_ecu.core.types import RadarObject, Role, V2VObject  # noqa: E402
from lcacc_ecu.units import kmh  # noqa: E402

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
duration_s = {duration}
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
GENTLE_LEADER = BRAKING_LEADER.replace("decel_mps2 = 6.0", "decel_mps2 = 3.0").replace(
    "brakes at 6 m/s^2", "brakes at 3 m/s^2").replace('"attack_braking_leader"',
                                                        '"attack_gentle_leader"')
AT_S = 3.0  # simulated time the attack starts
REPLAY_RECORD_S = 2.0  # the replay plays back what it recorded over this long before AT_S
RECOVER_WINDOW_S = 7.0  # each run goes on this long after its attack ends


SCENES = {"free": FREE_ROAD, "braking": BRAKING_LEADER, "gentle": GENTLE_LEADER}


def _scenario(folder: Path, scene: str, duration: float) -> str:
    path = folder / f"attack_{scene}.toml"
    path.write_text(SCENES[scene].format(duration=duration))
    return str(path)


class _Clock(can.Listener):
    """Simulated time from HIL_SYNC; on a secured run the harness verifies with the run's key
    (the tester's view: it holds the key, the forger does not)."""

    def __init__(self, verifier: SecOc | None = None) -> None:
        self.t = 0.0
        self._dec = sync_decoder()
        self.verifier = verifier
        self.last: dict[int, can.Message] = {}  # the last verified frame per ID

    def on_message_received(self, msg: can.Message) -> None:
        if self.verifier is not None:
            opened = self.verifier.open(msg)
            if opened is None:
                return
            msg = opened
        self.last[msg.arbitration_id] = msg
        s = self._dec(msg)
        if s is not None:
            self.t = s[1]


def _run_file(out: Path, name: str) -> Path | None:
    """A file of the running run (bus.url, secoc.key): in its work folder next to ``out``
    (``.NAME.partial-PID``) while it runs, in ``out`` once it is published."""
    found = sorted(out.parent.glob(f".{out.name}.partial-*/{name}"))
    if found:
        return found[0]
    return out / name if (out / name).exists() else None


def _read_line(out: Path, name: str, stop: threading.Event) -> str:
    end = time.monotonic() + 30
    text = ""
    while not text:  # the file is created 0600 first, then written: wait for its line
        path = _run_file(out, name)
        if path is not None:
            text = path.read_text().strip()
        if time.monotonic() > end or stop.is_set():
            return ""
        time.sleep(0.05)
    return text


def _attacker(out: Path, stop: threading.Event,
              secured: bool = False) -> tuple[can.BusABC, _Clock] | None:
    url = _read_line(out, "bus.url", stop)
    key = _read_line(out, secoc.KEY_FILE, stop) if secured else ""
    if not url or (secured and not key):
        return None
    bus = can.Bus(interface="remote", channel=url)
    verifier = SecOc(secoc.parse_key(key, secoc.KEY_FILE), load_database()) if key else None
    return bus, _Clock(verifier)


def _wait_sim(bus: can.BusABC, clock: _Clock, t: float, record: list | None = None,
              ids: frozenset[int] = frozenset()) -> None:
    end = time.monotonic() + 120
    while clock.t < t and time.monotonic() < end:
        msg = bus.recv(0.1)
        if msg is not None:
            clock.on_message_received(msg)
            if record is not None and msg.arbitration_id in ids:
                record.append((clock.t, msg))


def attack_spoof(bus: can.BusABC, clock: _Clock, attack_s: float = 1.0) -> dict[str, Any]:
    _wait_sim(bus, clock, AT_S)
    enc = Encoder()
    n = round(attack_s * 20)
    for _ in range(n):  # 90 deg throttle at 20 Hz, CRC and counters right
        bus.send(enc.encode("ECU_CMD", {"THROTTLE_ANGLE": 90.0, "BRAKE_PRESSURE": 0.0,
                                        "A_DES": 3.0, "STEP": 0}))
        time.sleep(0.05)
    return {"frames": n}


def attack_flood(bus: can.BusABC, clock: _Clock, attack_s: float = 2.0,
                 rate: float = 20_000.0) -> dict[str, Any]:
    _wait_sim(bus, clock, AT_S)
    plan = flood_plan(rate, attack_s, seed=1)
    t0 = time.monotonic()
    sent = send_flood(bus, plan)
    wall = time.monotonic() - t0
    return {"frames": sent, "offered_rate_hz": rate, "achieved_rate_hz": round(sent / wall)}


def attack_sync(bus: can.BusABC, clock: _Clock, attack_s: float = 0.1) -> dict[str, Any]:
    _wait_sim(bus, clock, AT_S)
    enc = Encoder()
    # CRC-valid syncs far ahead in time and step, 5 ms apart: a lock-step run covers its
    # remaining seconds in well under one wall second, so a slower burst may outlive the run
    for k in range(20):
        bus.send(enc.encode("HIL_SYNC", {"STEP": 100_000 + k, "SIM_TIME": 5000.0 + k}))
        time.sleep(0.005)
    return {"frames": 20}


def attack_replay(bus: can.BusABC, clock: _Clock, attack_s: float = 2.0) -> dict[str, Any]:
    """2 s of the leader's OBJ_LO/V2V_LO recorded before AT_S, played back from AT_S for
    ``attack_s`` simulated seconds (the recording again from its start when it runs out)."""
    ids = frozenset({message_id("OBJ_LO"), message_id("V2V_LO")})
    record: list[tuple[float, can.Message]] = []
    _wait_sim(bus, clock, AT_S - REPLAY_RECORD_S)
    _wait_sim(bus, clock, AT_S, record, ids)
    sent = 0
    loops = math.ceil(attack_s / REPLAY_RECORD_S - 1e-9) if record else 0
    for loop in range(loops):
        shift = (loop + 1) * REPLAY_RECORD_S
        for t_rec, msg in record:  # in counter order, at the recorded simulated rate: the
            # attack covers its simulated seconds however fast the lock-step run goes (paced
            # on wall time it outlasted the whole run on a fast machine)
            if t_rec + shift >= AT_S + attack_s:
                break
            _wait_sim(bus, clock, t_rec + shift)
            bus.send(can.Message(arbitration_id=msg.arbitration_id, data=msg.data,
                                 is_extended_id=False, is_fd=msg.is_fd))
            sent += 1
    return {"frames": sent}


def attack_forge(bus: can.BusABC, clock: _Clock, attack_s: float = 4.0) -> dict[str, Any]:
    """The real OBJ_LO/V2V_LO silenced (the tester's fault injection: a radar unplugged) and a
    consistent fake leader in their place from 0.1 s later: the last picture before AT_S,
    steady (gap kept, relative speed 0, its own speed), with right CRCs and counters but no
    key."""
    _wait_sim(bus, clock, AT_S)
    db = load_database()
    obj, v2v = (db.get_message_by_name(n) for n in ("OBJ_LO", "V2V_LO"))
    seen_obj, seen_v2v = clock.last.get(obj.frame_id), clock.last.get(v2v.frame_id)
    if seen_obj is None or seen_v2v is None:
        return {"frames": 0, "error": "no leader seen before the attack"}
    radar = obj.decode(seen_obj.data)
    v2v_now = v2v.decode(seen_v2v.data)
    tester = Contract()
    for name in ("OBJ_LO", "V2V_LO"):  # signed with the run's key when it has one
        frame = tester.encode_inject(InjectCommand.FAULT, fault_kind=FaultKind.DROP,
                                     target_id=name, duration_s=attack_s)
        bus.send(clock.verifier.sign(frame) if clock.verifier is not None else frame)
    forger = Contract()  # its own counters, the public CRC; no key
    sent = 0
    # from the plant's first silent step on (the drop applies at its next step), within the
    # 125 ms timeout: the forgery takes the stream over instead of interleaving with it
    for k in range(2, round(attack_s * 20)):
        _wait_sim(bus, clock, AT_S + 0.05 * k)
        bus.send(forger.encode_radar(Role.LO, RadarObject(
            present=True, valid=True, gap_m=float(radar["OBJ_LO_GAP"]), rel_speed_mps=0.0,
            object_id=int(radar["OBJ_LO_OBJECT_ID"]))))
        sent += 1
        if k % 2 == 0:
            bus.send(forger.encode_v2v(Role.LO, V2VObject(
                valid=True, age_s=0.1, speed_mps=float(v2v_now["V2V_LO_SPEED"]),
                accel_mps2=0.0, gap_m=float(v2v_now["V2V_LO_GAP"]),
                object_id=int(v2v_now["V2V_LO_OBJECT_ID"]))))
            sent += 1
    return {"frames": sent}


ATTACKS = {"spoof": (attack_spoof, "free", "lockstep"), "flood": (attack_flood, "free", "realtime"),
           "sync": (attack_sync, "free", "lockstep"),
           "replay": (attack_replay, "braking", "lockstep"),
           "forge": (attack_forge, "gentle", "lockstep")}


def recovered_after(rows: list[dict[str, Any]], attack_end_s: float) -> float | None:
    """Simulated seconds from the attack's end until the ECU is engaged again with valid
    inputs and no takeover request, and stays so to the end of the run (None: it is not)."""
    since = None
    for row in rows:
        if row["t_s"] < attack_end_s:
            continue
        ok = (row["mode"] in ("CC", "ACC", "LCACC") and not row["takeover"]
              and row["ecu_inputs_valid"])
        since = (since if since is not None else row["t_s"]) if ok else None
    return None if since is None else round(max(since - attack_end_s, 0.0), 2)


def bench(name: str, out: Path, duration: float = 10.0,
          attack_s: float | None = None, secured: bool = False) -> dict[str, Any]:
    """One attack of ``attack_s`` (None: the attack's default) on a run of ``duration``;
    ``secured``: the run with ``--secoc`` (authenticated frames)."""
    fn, scen, clock_kind = ATTACKS[name]
    attack_s = attack_s if attack_s is not None else DEFAULT_ATTACK_S[name]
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
                                     clock_kind, "--out", str(run_dir), "--quiet",
                                     "--no-report", *(["--secoc"] if secured else [])],
                                    stdout=subprocess.DEVNULL, stderr=err)
    stop = threading.Event()
    info: dict[str, Any] = {}
    try:
        got = _attacker(run_dir, stop, secured)
        if got is not None:
            bus, clock = got
            try:
                info = fn(bus, clock, attack_s)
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
        "attack": name, "attack_s": attack_s, "scenario": scen, "clock": clock_kind,
        "secoc": secured, **info,
        "secoc_rejected": (sec.get("secoc") or {}).get("ecu", {}).get("rejected")
        if sec.get("secoc") else None,
        "recovered_after_s": recovered_after(rows, AT_S + attack_s),
        "detected_after_s": first,
        "ecu_foreign_latched_after_s": None if ecu_sec.get("foreign_sender", {}).get(
            "latched_at_s") is None else round(ecu_sec["foreign_sender"]["latched_at_s"] - AT_S, 3),
        "plant_lockout": cmd.get("latched_at_s") is not None,
        "sync_ignored": ecu_sec.get("sync_ignored"),
        "e2e_trips": ecu_sec.get("e2e_trips"), "implausible": ecu_sec.get("implausible"),
        "bus_disturbances": ecu_sec.get("bus_disturbances"),
        "collision": any(r["collision"] for r in rows),
        "min_speed_after_kmh": (round(kmh(min(r["v_host_mps"] for r in after)), 1)
                                if after else None),
        "fault_steps": sum(r["mode"] == "FAULT" for r in after),
        "ecu_period_mean_ms": summary.get("ecu_period_mean_ms"),
        "deadline_misses": summary.get("deadline_misses"),
        "error": summary.get("error"),
    }


DEFAULT_ATTACK_S = {"spoof": 1.0, "flood": 2.0, "sync": 0.1, "replay": 2.0, "forge": 4.0}
#: The cases of docs/security.md's generated table: (attack, simulated seconds of attack,
#: run with --secoc).
TABLE_CASES = (("spoof", 1.0, False), ("sync", 0.1, False), ("replay", 2.0, False),
               ("replay", 6.0, False), ("flood", 2.0, False), ("flood", 6.0, False),
               ("forge", 4.0, False), ("forge", 4.0, True), ("spoof", 1.0, True),
               ("replay", 2.0, True))
BEGIN = "<!-- BEGIN ATTACK TABLE -->"
END = "<!-- END ATTACK TABLE -->"
SCENE_TEXT = {"free": "free road 80 km/h", "braking": "following at 90 km/h, 1.5 s; Lo brakes "
              "at 6 m/s^2 to a stop 0.5 s into the attack",
              "gentle": "following at 90 km/h, 1.5 s; Lo brakes at 3 m/s^2 for 5 s from 0.5 s "
              "into the attack"}


def table(results: list[dict[str, Any]]) -> str:
    """docs/security.md's measured table: one row per attack and duration."""
    def fmt(v: Any) -> str:
        return "-" if v is None else str(v)

    lines = ["| attack | seconds | frames | scene / clock | detected after (s) | lowest speed "
             "after (km/h) | recovered after its end (s) | FAULT steps | collision |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in results:
        detected = ", ".join(f"{k} {v}" for k, v in sorted(r["detected_after_s"].items(),
                                                           key=lambda kv: kv[1]))
        if r.get("sync_ignored"):
            detected = ", ".join(x for x in (detected, f"{r['sync_ignored']} syncs ignored") if x)
        dropped = sum((r.get("secoc_rejected") or {}).values())
        if dropped:
            detected = ", ".join(x for x in (f"{dropped} frames dropped by SecOC", detected) if x)
        if r.get("error"):
            detected = f"run error: {r['error']}"
        recovered = fmt(r["recovered_after_s"])
        if r["recovered_after_s"] is None:
            recovered = ("never: the lockout is latched until restart"
                         if r["ecu_foreign_latched_after_s"] is not None
                         else f"not within {RECOVER_WINDOW_S:g} s")
        frames = "SecOC (CAN FD)" if r.get("secoc") else "classic"
        lines.append(f"| {r['attack']} | {r['attack_s']} | {frames} | "
                     f"{SCENE_TEXT[r['scenario']]} / "
                     f"{r['clock']} | {detected or '-'} | {fmt(r['min_speed_after_kmh'])} | "
                     f"{recovered} | {r['fault_steps']} | {'yes' if r['collision'] else 'no'} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("attacks", nargs="*", metavar="ATTACK",
                    help=f"of {sorted(ATTACKS)} (default: all)")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--secoc", action="store_true", help="run with lcacc run --secoc")
    ap.add_argument("--write", type=Path, default=None, metavar="MARKDOWN",
                    help="run the table's cases and rewrite its region in this file "
                         "(docs/security.md)")
    args = ap.parse_args(argv)
    base = args.out or Path(tempfile.mkdtemp(prefix="attack-bench-"))
    if args.write is not None:
        if args.attacks:
            ap.error("--write runs the table's own cases: give no ATTACK")
        text = args.write.read_text()
        if BEGIN not in text or END not in text:
            ap.error(f"{args.write} has no {BEGIN} ... {END} region")
        results = []
        for name, seconds, secured in TABLE_CASES:
            r = bench(name, base / f"{name}-{seconds}-{'secoc' if secured else 'classic'}",
                      AT_S + seconds + RECOVER_WINDOW_S, seconds, secured)
            print(json.dumps(r), flush=True)
            results.append(r)
        args.write.write_text(replace_between(text, BEGIN, END, table(results)))
        return 0
    unknown = [a for a in args.attacks if a not in ATTACKS]
    if unknown:
        ap.error(f"unknown attack(s) {unknown}; known: {sorted(ATTACKS)}")
    for name in args.attacks or list(ATTACKS):
        print(json.dumps(bench(name, base / name, secured=args.secoc)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
