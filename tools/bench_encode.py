"""Per-frame encode cost of the contract's path (``Encoder.encode_saturated``: clamp and pack in
one pass), of ``Encoder.encode_in_range`` (values already in range) and of cantools' own strict
encode (``Encoder.encode``), and what ``lcacc run --secoc`` adds per frame
(``SecOc.sign`` at the sender, ``SecOc.open`` at the receiver: AES-128-CMAC and the freshness
check), best of 5 x 5000 frames.

    .venv/bin/python tools/bench_encode.py
"""

from __future__ import annotations

import time

from lcacc_ecu.can.codec import Encoder
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.can.secoc import SecOc

FRAMES = {
    "ECU_STATUS": dict(MODE=3, WARNING=0, WARNING_MASK=0, SOLVER_STATUS=0, VALID=1, COOP=1,
                       LAMBDA_LO=0.6, LAMBDA_LD=0.4, LANE_PROGRESS=0.25, DEGRADED=0,
                       TAKEOVER=0, TIME_GAP=1.4),
    "OBJ_LO": dict(PRESENT=1, LANE=0, GAP=37.5, REL_SPEED=-1.25, OBJECT_ID=3),
    # multiplexed: one of its five pages (the packer takes that page's bits)
    "ECU_DIAG": dict(PAGE=0, COMPUTE_TIME=412.0, LATENESS=180.0, DEADLINE_MISSES=0),
}


def best_us(encode, name: str, values: dict, n: int = 5000, repeat: int = 5) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            encode(name, values)
        best = min(best, (time.perf_counter() - t0) / n * 1e6)
    return best


def secoc_us(frame, n: int = 5000, repeat: int = 5) -> tuple[float, float]:
    """Best us per frame to sign ``frame`` and to open (verify) the signed frames."""
    key = bytes(range(16))
    sign_best = open_best = float("inf")
    for _ in range(repeat):
        signer, receiver = SecOc(key, load_database()), SecOc(key, load_database())
        t0 = time.perf_counter()
        signed = [signer.sign(frame) for _ in range(n)]
        t1 = time.perf_counter()
        for msg in signed:
            receiver.open(msg)
        t2 = time.perf_counter()
        assert receiver.totals() == {"auth": 0, "freshness": 0}
        sign_best = min(sign_best, (t1 - t0) / n * 1e6)
        open_best = min(open_best, (t2 - t1) / n * 1e6)
    return sign_best, open_best


def main() -> None:
    enc = Encoder()
    for name, values in FRAMES.items():
        saturated = best_us(enc.encode_saturated, name, values)
        fast = best_us(enc.encode_in_range, name, values)
        strict = best_us(enc.encode, name, values)
        sign, verify = secoc_us(enc.encode_in_range(name, values))
        print(f"{name:11s} encode_saturated {saturated:5.1f} us/frame, encode_in_range "
              f"{fast:5.1f}, cantools strict {strict:5.1f}; SecOC sign {sign:4.1f}, "
              f"verify {verify:4.1f}")


if __name__ == "__main__":
    main()
