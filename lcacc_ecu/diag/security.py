"""SecurityAccess (0x27) level 1: seed/key, attempt counter and lockout delay (pure).

The key of a 4-byte seed ``s`` (big-endian integer) is::

    key = rotl32(s XOR 0x4C434143, 7) + 0x20150000   (mod 2**32)   # 0x4C434143 = "LCAC"

This is an *obfuscation*, not cryptographic protection: anyone who reads this file (or
docs/diagnostics.md) can unlock the ECU. It keeps a tester from writing calibration by
accident, as level-1 access does on production ECUs. :data:`MAX_ATTEMPTS` wrong keys in a
row lock the level for :data:`DELAY_S` (exceededNumberOfAttempts, then
requiredTimeDelayNotExpired for every seed request until the delay is over). Time enters as
``now_s``; the seed comes from the caller's random source.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

MASK = 0x4C434143
ADD = 0x20150000
MAX_ATTEMPTS = 3
DELAY_S = 10.0
SEED_BYTES = 4


def key_for(seed: bytes) -> bytes:
    """The documented key of ``seed`` (4 bytes)."""
    if len(seed) != SEED_BYTES:
        raise ValueError(f"seed must be {SEED_BYTES} bytes (got {len(seed)})")
    x = int.from_bytes(seed, "big") ^ MASK
    x = ((x << 7) | (x >> 25)) & 0xFFFFFFFF
    return ((x + ADD) & 0xFFFFFFFF).to_bytes(4, "big")


class Denied(Exception):
    """A SecurityAccess step refused; ``nrc`` is the ISO 14229 negative response code."""

    def __init__(self, nrc: int) -> None:
        super().__init__(f"NRC 0x{nrc:02X}")
        self.nrc = nrc


# NRCs used here (ISO 14229-1 table A.1)
REQUEST_SEQUENCE_ERROR = 0x24
INVALID_KEY = 0x35
EXCEEDED_NUMBER_OF_ATTEMPTS = 0x36
REQUIRED_TIME_DELAY_NOT_EXPIRED = 0x37


@dataclass
class SecurityAccess:
    """Level 1 state of one server: locked/unlocked, the seed handed out, failed attempts."""

    random_bytes: Callable[[int], bytes]
    unlocked: bool = False
    attempts: int = 0
    locked_until_s: float | None = None
    _seed: bytes | None = None

    def request_seed(self, now_s: float) -> bytes:
        """The seed (all zeros when already unlocked, as ISO 14229 requires)."""
        if self.locked_until_s is not None:
            if now_s < self.locked_until_s:
                raise Denied(REQUIRED_TIME_DELAY_NOT_EXPIRED)
            self.locked_until_s = None
            self.attempts = 0
        if self.unlocked:
            return bytes(SEED_BYTES)
        seed = self.random_bytes(SEED_BYTES)
        if seed == bytes(SEED_BYTES):  # a zero seed means "unlocked" to the tester
            seed = b"\x00\x00\x00\x01"
        self._seed = seed
        return seed

    def send_key(self, key: bytes, now_s: float) -> None:
        """Check ``key`` against the last seed; unlocks or raises :class:`Denied`."""
        if self._seed is None:
            raise Denied(REQUEST_SEQUENCE_ERROR)
        seed, self._seed = self._seed, None  # one key per seed
        if key == key_for(seed):
            self.unlocked, self.attempts = True, 0
            return
        self.attempts += 1
        if self.attempts >= MAX_ATTEMPTS:
            self.locked_until_s = now_s + DELAY_S
            raise Denied(EXCEEDED_NUMBER_OF_ATTEMPTS)
        raise Denied(INVALID_KEY)

    def lock(self) -> None:
        """Session change or reset: access is lost (the attempt counter and delay stay)."""
        self.unlocked = False
        self._seed = None
