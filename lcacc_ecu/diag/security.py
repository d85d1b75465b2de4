"""SecurityAccess (0x27) level 1: seed/key with a per-ECU secret, attempt counter and lockout
delay (pure).

The key of a 4-byte seed is the first 4 bytes of HMAC-SHA256(secret, seed), with a secret of
at least :data:`MIN_SECRET_BYTES` random bytes that only this ECU and its testers hold: the
ECU reads it from :data:`SECRET_ENV` (hex), ``lcacc run`` makes one per run (the run folder's
``uds.key``, 0600) and ``lcacc diag`` reads it from ``--uds-secret-file`` or the same variable.
An ECU without a secret refuses SecurityAccess (conditionsNotCorrect): it cannot be unlocked
at all. The algorithm is public; the secret is not (the documented XOR-and-rotate key of the
first version unlocked any ECU from the docs alone). :data:`MAX_ATTEMPTS` wrong keys in a row
lock the level for :data:`DELAY_S` (exceededNumberOfAttempts, then
requiredTimeDelayNotExpired for every seed request until the delay is over): guessing 2^32
keys at 3 per 10 s is out of reach. Time enters as ``now_s``; the seed comes from the
caller's random source.
"""

from __future__ import annotations

import hashlib
import hmac
from collections.abc import Callable, Mapping
from dataclasses import dataclass

MAX_ATTEMPTS = 3
DELAY_S = 10.0
SEED_BYTES = 4
MIN_SECRET_BYTES = 16
SECRET_ENV = "LCACC_UDS_SECRET"


def key_for(seed: bytes, secret: bytes) -> bytes:
    """The key of ``seed`` (4 bytes) under ``secret``: HMAC-SHA256, first 4 bytes."""
    if len(seed) != SEED_BYTES:
        raise ValueError(f"seed must be {SEED_BYTES} bytes (got {len(seed)})")
    return hmac.new(secret, seed, hashlib.sha256).digest()[:SEED_BYTES]


def parse_secret(text: str, where: str) -> bytes:
    """The secret written as hex (``where`` names its source in the error)."""
    try:
        secret = bytes.fromhex(text.strip())
    except ValueError:
        raise ValueError(f"{where}: the SecurityAccess secret must be hex digits") from None
    if len(secret) < MIN_SECRET_BYTES:
        raise ValueError(f"{where}: the SecurityAccess secret must be at least "
                         f"{MIN_SECRET_BYTES} bytes ({2 * MIN_SECRET_BYTES} hex digits), got "
                         f"{len(secret)}")
    return secret


def secret_from_env(environ: Mapping[str, str]) -> bytes | None:
    """The secret in :data:`SECRET_ENV` (None when unset or empty; ValueError when bad)."""
    text = environ.get(SECRET_ENV, "")
    return parse_secret(text, SECRET_ENV) if text.strip() else None


class Denied(Exception):
    """A SecurityAccess step refused; ``nrc`` is the ISO 14229 negative response code."""

    def __init__(self, nrc: int) -> None:
        super().__init__(f"NRC 0x{nrc:02X}")
        self.nrc = nrc


# NRCs used here (ISO 14229-1 table A.1)
CONDITIONS_NOT_CORRECT = 0x22
REQUEST_SEQUENCE_ERROR = 0x24
INVALID_KEY = 0x35
EXCEEDED_NUMBER_OF_ATTEMPTS = 0x36
REQUIRED_TIME_DELAY_NOT_EXPIRED = 0x37


@dataclass
class SecurityAccess:
    """Level 1 state of one server: locked/unlocked, the seed handed out, failed attempts."""

    random_bytes: Callable[[int], bytes]
    secret: bytes | None = None  # None: no secret provisioned, level 1 cannot be unlocked
    unlocked: bool = False
    attempts: int = 0
    locked_until_s: float | None = None
    _seed: bytes | None = None

    def request_seed(self, now_s: float) -> bytes:
        """The seed (all zeros when already unlocked, as ISO 14229 requires)."""
        if self.secret is None:
            raise Denied(CONDITIONS_NOT_CORRECT)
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
        assert self.secret is not None  # a seed was handed out only with a secret
        if hmac.compare_digest(key, key_for(seed, self.secret)):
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
