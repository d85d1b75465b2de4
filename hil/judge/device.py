"""The device under test's health, judged when the ECU is not ours (``lcacc run --ecu external``).

A HIL rig judges the device before its driving: a device that stops commanding, keeps the
wrong cycle, breaks end-to-end protection or never engages fails by name, with the simulated
time it happened. The figures come from the plant (plant.json: its watchdog, its
``device`` block of ``hil.rig.device_monitor``) and the trace.

- ``device.command_timeout``: the plant's watchdog never tripped (no ECU_CMD for longer than
  the scenario's ``watchdog_s``); value: trips, at the first.
- ``device.cycle_time`` (real time): the median ECU_CMD period within ``CYCLE_TOL`` of the
  DBC's cycle time (the rate; gaps are the command timeout's); lock-step: not judged (the plant
  sets the pace).
- ``device.e2e``: no ECU_CMD/ECU_STATUS frame rejected (CRC, alive counter, DLC, range).
- ``device.engaged``: once the driver asks (main switch on, no brake pedal, the host above the
  rig's ``modes.min_speed_mps``), the device is in CC/ACC/LCACC within ``ENGAGE_WITHIN_S``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from hil.judge.registry import CheckResult, Reading
from hil.trace import Row

CYCLE_TOL = 0.05  # relative: 50 ms +-2.5 ms, as a real-time node keeps it (docs/realtime.md)
ENGAGE_WITHIN_S = 1.0  # the driver's request to an automatic mode; ours takes one cycle
AUTOMATIC = frozenset({"CC", "ACC", "LCACC"})



def command_timeout(plant: Mapping[str, Any]) -> CheckResult:
    wd = plant.get("watchdog") or {}
    trips = int(wd.get("trips", 0))
    what = f"times no valid ECU_CMD came for {wd.get('timeout_s', 0.3):g} s"
    if trips > 1 and wd.get("trips_s"):
        shown = ", ".join(f"{t:g}" for t in wd["trips_s"][:5])
        what += f" (from {shown}{', ...' if trips > 5 else ''} s)"
    return Reading(what).result("device.command_timeout", trips == 0, float(trips), 0.0,
                                at_s=wd.get("first_trip_s"))


def cycle_time(plant: Mapping[str, Any], clock: str, cycle_ms: float) -> CheckResult:
    median = ((plant.get("device") or {}).get("cmd_period_ms") or {}).get("median")
    reading = Reading(f"median ECU_CMD period off the DBC's {cycle_ms:g} ms by", "%",
                      absent="lock-step: the plant sets the pace" if clock == "lockstep"
                      else "fewer than two ECU_CMD frames")
    if clock == "lockstep" or median is None:
        return reading.result("device.cycle_time", True, None, 100 * CYCLE_TOL, judged=False)
    off = 100.0 * abs(median - cycle_ms) / cycle_ms
    return reading.result("device.cycle_time", off <= 100 * CYCLE_TOL + 1e-9, off,
                          100 * CYCLE_TOL)


def e2e(plant: Mapping[str, Any]) -> CheckResult:
    dev = plant.get("device") or {}
    bad = int(dev.get("rejected_total", 0))
    first = dev.get("first_reject") or {}
    what = "ECU_CMD/ECU_STATUS frames rejected (CRC, counter, DLC, range)"
    if first:
        what += f", first {first['message']} {first['kind']}"
    return Reading(what).result("device.e2e", bad == 0, float(bad), 0.0, at_s=first.get("t_s"))


def engaged(rows: Sequence[Row], min_speed_mps: float) -> CheckResult:
    def asked(r: Row) -> bool:
        return (float(r["acc_main"]) != 0 and float(r["pedal_brake"]) == 0
                and float(r["v_host_mps"]) >= min_speed_mps)

    start = next((float(r["t_s"]) for r in rows if asked(r)), None)
    reading = Reading("delay from the driver's request to an automatic mode", "s",
                      absent="the driver never asked (main switch, speed, no brake)"
                      if start is None else "the device never engaged")
    if start is None:
        return reading.result("device.engaged", True, None, ENGAGE_WITHIN_S, judged=False)
    on = next((float(r["t_s"]) for r in rows
               if float(r["t_s"]) >= start - 1e-9 and str(r["mode"]) in AUTOMATIC), None)
    if on is None:
        return reading.result("device.engaged", False, None, ENGAGE_WITHIN_S, at_s=start)
    delay = on - start
    ok = delay <= ENGAGE_WITHIN_S + 1e-9
    return reading.result("device.engaged", ok, delay, ENGAGE_WITHIN_S,
                          at_s=None if ok else start)


def device_checks(plant: Mapping[str, Any], rows: Sequence[Row], clock: str,
                  cycle_ms: float, min_speed_mps: float) -> list[CheckResult]:
    """The four device checks, in order."""
    out = [command_timeout(plant), cycle_time(plant, clock, cycle_ms), e2e(plant)]
    out.append(engaged(rows, min_speed_mps) if rows else Reading(
        "delay to an automatic mode", "s", absent="no trace rows").result(
        "device.engaged", False, None, ENGAGE_WITHIN_S))
    return out
