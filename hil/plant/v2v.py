"""V2V: the radio channel between the surrounding vehicles and the host's on-board unit.

Every V2V-equipped vehicle broadcasts a basic safety message (SAE J2735 BSM: its speed,
acceleration and GNSS position) at ``rate_hz`` with its own seeded phase; a message is sent at
the plant step at which its slot falls (its content is that step's truth). Each message then

- is **lost** by a two-state Gilbert-Elliott channel per sender (good: delivered, bad: lost),
  parametrised by the stationary loss fraction ``loss`` and the mean burst length
  ``burst_length`` (messages): p(bad -> good) = 1 / burst, p(good -> bad) =
  loss p(bad -> good) / (1 - loss); in the good state it is lost besides with the distance term
  ``distance_loss (d / range_m)^2`` and always beyond ``range_m``;
- is **delayed** by ``latency_s`` plus an exponential jitter of mean ``latency_jitter_s`` and
  relayed by the OBU on the first step at or after its arrival; a message older than one already
  relayed for its sender (overtaken by jitter) is discarded;
- carries the sender's speed and acceleration with seeded Gaussian noise and the gap from the two
  GNSS positions with a relative GNSS error that is a first-order Gauss-Markov process per
  sender (std ``gnss_error_m``, correlation time ``gnss_tau_s``).

The OBU relays, per role, the newest message of the role's current vehicle that arrived this
step (one V2V_xx frame, with the message's age). When the role's vehicle changes or leaves (or
is not equipped) it sends one frame with OBJECT_ID 0, "nobody in this role sends V2V", so the
ECU does not keep the previous vehicle's messages for the role until they time out; after
that a role without a V2V vehicle gets no frames.
All draws come from per-sender generators seeded by (scenario seed, object id): a run's channel
depends only on the seed and the traffic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from lcacc_ecu.core.types import ROLES, Role, V2VObject


@dataclass(frozen=True)
class V2VSpec:
    """The V2V channel of one scenario (defaults: 10 Hz, ~30 ms latency, no loss)."""

    rate_hz: float = 10.0  # SAE J2735 BSM rate
    latency_s: float = 0.02  # fixed part of the latency
    latency_jitter_s: float = 0.01  # mean of the exponential extra latency
    loss: float = 0.0  # stationary loss fraction of the Gilbert-Elliott channel
    burst_length: float = 1.0  # mean messages per loss burst (1: independent losses)
    distance_loss: float = 0.0  # extra loss at range_m (quadratic in distance)
    range_m: float = 300.0  # no message arrives from farther
    gnss_error_m: float = 1.0  # std of the relative longitudinal GNSS position error
    gnss_tau_s: float = 5.0  # its correlation time
    speed_noise_mps: float = 0.0  # standard deviations
    accel_noise_mps2: float = 0.0


@dataclass(frozen=True)
class V2VTruth:
    """True state of one role vehicle as its BSM reports it."""

    object_id: int
    gap_m: float  # bumper to bumper, >= 0
    speed_mps: float
    accel_mps2: float
    equipped: bool = True  # False: the vehicle sends no V2V (``v2v = false``)


@dataclass
class _Sender:
    """Channel state of one sending vehicle."""

    rng: np.random.Generator
    phase_s: float
    slot: int = -1  # index of the last transmission slot used
    bad: bool = False  # Gilbert-Elliott state
    gnss_m: float = 0.0
    last_tx_s: float | None = None
    pending: list[tuple[float, V2VObject, float]] = field(default_factory=list)  # arrival, msg, tx
    relayed_tx_s: float = -math.inf
    sent: int = 0
    lost: int = 0


class V2VChannel:
    """Messages of the role vehicles through the channel, one call per simulation step."""

    def __init__(self, spec: V2VSpec, step_s: float, seed: int) -> None:
        self.spec = spec
        self.step_s = step_s
        self._seed = seed
        self._senders: dict[int, _Sender] = {}
        self._relayed: dict[Role, int] = {}  # object id last relayed per role (0: cleared)
        p_bg = 1.0 / spec.burst_length
        self._p_bg = p_bg
        self._p_gb = min(spec.loss * p_bg / (1.0 - spec.loss), 1.0) if spec.loss < 1.0 else 1.0

    def _sender(self, object_id: int) -> _Sender:
        s = self._senders.get(object_id)
        if s is None:
            seq = np.random.SeedSequence(self._seed, spawn_key=(2, object_id))
            rng = np.random.default_rng(seq)
            phase = float(rng.random()) / self.spec.rate_hz
            s = _Sender(rng, phase, gnss_m=self.spec.gnss_error_m * float(rng.standard_normal()))
            s.bad = bool(rng.random() < self.spec.loss)  # start in the stationary distribution
            self._senders[object_id] = s
        return s

    def _lost(self, s: _Sender, gap_m: float) -> bool:
        spec, r = self.spec, s.rng.random(2).tolist()
        s.bad = (r[0] >= self._p_bg) if s.bad else (r[0] < self._p_gb)
        if s.bad or gap_m > spec.range_m:
            return True
        return r[1] < spec.distance_loss * (gap_m / spec.range_m) ** 2

    def _transmit(self, s: _Sender, t: V2VTruth, t_s: float) -> None:
        spec = self.spec
        n = s.rng.standard_normal(4).tolist()
        if s.last_tx_s is not None:  # Gauss-Markov GNSS error since the last message
            rho = math.exp(-(t_s - s.last_tx_s) / spec.gnss_tau_s)
            s.gnss_m = rho * s.gnss_m + spec.gnss_error_m * math.sqrt(1.0 - rho * rho) * n[0]
        s.last_tx_s = t_s
        s.sent += 1
        if self._lost(s, t.gap_m):
            s.lost += 1
            return
        msg = V2VObject(valid=True, age_s=0.0,
                        speed_mps=max(t.speed_mps + spec.speed_noise_mps * n[1], 0.0),
                        accel_mps2=t.accel_mps2 + spec.accel_noise_mps2 * n[2],
                        gap_m=max(t.gap_m + s.gnss_m, 0.0), object_id=t.object_id)
        latency = spec.latency_s + spec.latency_jitter_s * float(s.rng.exponential())
        s.pending.append((t_s + latency, msg, t_s))

    def measure(self, t_s: float, truths: dict[Role, V2VTruth | None]
                ) -> dict[Role, V2VObject | None]:
        """This step's relayed messages per role (None: no frame); call once per step."""
        rate = self.spec.rate_hz
        out: dict[Role, V2VObject | None] = dict.fromkeys(ROLES)
        for role in ROLES:
            t = truths.get(role)
            oid = t.object_id if t is not None and t.equipped else 0
            if self._relayed.get(role, 0) not in (0, oid):  # the role's sender changed
                self._relayed[role] = 0
                out[role] = V2VObject(valid=True, age_s=0.0)  # OBJECT_ID 0: role cleared
            if t is None or not t.equipped:
                continue
            s = self._sender(t.object_id)
            slot = math.floor((t_s - s.phase_s) * rate + 1e-9)
            if slot > s.slot:  # this step holds a transmission slot of the sender
                s.slot = slot
                self._transmit(s, t, t_s)
            arrived = [m for m in s.pending if m[0] <= t_s + 1e-9]
            if not arrived:
                continue
            s.pending = [m for m in s.pending if m[0] > t_s + 1e-9]
            _, msg, tx = max(arrived, key=lambda m: m[2])
            if tx <= s.relayed_tx_s:
                continue  # overtaken: a newer message was already relayed
            s.relayed_tx_s = tx
            self._relayed[role] = t.object_id
            out[role] = V2VObject(True, t_s - tx, msg.speed_mps, msg.accel_mps2, msg.gap_m,
                                  msg.object_id)
        return out

    def loss_fraction(self) -> float:
        """Messages lost so far over messages sent (all senders), for reports and tests."""
        sent = sum(s.sent for s in self._senders.values())
        return sum(s.lost for s in self._senders.values()) / sent if sent else 0.0
