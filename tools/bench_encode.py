"""Per-frame encode cost of the contract's fast path (``Encoder.encode_in_range``) against
cantools' own strict encode (``Encoder.encode``), best of 5 x 5000 frames.

    .venv/bin/python tools/bench_encode.py
"""

from __future__ import annotations

import time

from lcacc_ecu.can.codec import Encoder

FRAMES = {
    "ECU_STATUS": dict(MODE=3, WARNING=0, WARNING_MASK=0, SOLVER_STATUS=0, VALID=1, COOP=1,
                       LAMBDA_LO=0.6, LAMBDA_LD=0.4, LANE_PROGRESS=0.25, DEGRADED=0,
                       TAKEOVER=0, TIME_GAP=1.4),
    "OBJ_LO": dict(PRESENT=1, LANE=0, GAP=37.5, REL_SPEED=-1.25, OBJECT_ID=3),
}


def best_us(encode, name: str, values: dict, n: int = 5000, repeat: int = 5) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            encode(name, values)
        best = min(best, (time.perf_counter() - t0) / n * 1e6)
    return best


def main() -> None:
    enc = Encoder()
    for name, values in FRAMES.items():
        fast = best_us(enc.encode_in_range, name, values)
        strict = best_us(enc.encode, name, values)
        print(f"{name:11s} encode_in_range {fast:5.1f} us/frame, cantools strict {strict:5.1f}")


if __name__ == "__main__":
    main()
