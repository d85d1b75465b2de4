#!/usr/bin/env python3
"""Coast-down of the plant's car in first gear: the creep line the ECU's inverse model needs.

    python tools/coastdown.py            # print the measured line and the ECU's model of it

In first gear the plant's torque converter is open (its lock-up closes from 2nd): with the
throttle closed the idle governor drives the car through the converter, so it creeps at
~1.5 m/s on the flat instead of decelerating at the engine's drag. The ECU's physical model
(engine drag through the gearbox) says -0.72 m/s^2 there at any speed; this measures what the
car does, as a coast-down test on a vehicle would: the car released with the throttle closed
and the brakes off from rest (it creeps up) and from the top of first gear (it slows down),
the acceleration averaged per 0.5 m/s speed bin over both runs. ``vehicle.creep_speed_mps``
and ``vehicle.creep_accel_mps2`` (lcacc_ecu/core/params.py) are this table; ``vehicle.creep_line =
false`` (the paper profile) keeps the drag model.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hil.plant.vehicle import LongitudinalVehicle, PlantVehicleParams  # noqa: E402
from lcacc_ecu.core.inverse import InverseModel  # noqa: E402
from lcacc_ecu.core.params import Params  # noqa: E402

STEP_S = 0.05
BIN_MPS = 0.5
SETTLE_S = 1.0  # the first second after a release is the converter's transient, not the line


def samples(start_mps: float, seconds: float) -> list[tuple[float, float]]:
    """(speed, acceleration) every step of a closed-throttle, brakes-off run in first gear."""
    car = LongitudinalVehicle(PlantVehicleParams(), speed_mps=start_mps, gear=1)
    out = []
    for k in range(round(seconds / STEP_S)):
        v0 = car.speed_mps
        car.advance(0.0, 0.0, STEP_S)
        if car.gear == 1 and (k + 1) * STEP_S > SETTLE_S:
            out.append((0.5 * (v0 + car.speed_mps), (car.speed_mps - v0) / STEP_S))
    return out


def creep_line() -> list[tuple[float, float]]:
    """Mean acceleration per speed bin (bin centre, m/s^2) over both releases."""
    bins: dict[int, list[float]] = {}
    for v, a in samples(0.0, 20.0) + samples(4.5, 20.0):
        bins.setdefault(int(v // BIN_MPS), []).append(a)
    return [((k + 0.5) * BIN_MPS, sum(a) / len(a)) for k, a in sorted(bins.items())]


def main() -> int:
    model = InverseModel(Params().vehicle)
    physical = InverseModel(dataclasses.replace(Params().vehicle, creep_line=False))
    print("speed m/s | plant's car, 1st gear | ECU with the creep line | ECU physical model")
    for v, a in creep_line():
        print(f"{v:9.2f} | {a:21.3f} | {model.coast_accel(v, 1):23.3f} | "
              f"{physical.coast_accel(v, 1):17.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
