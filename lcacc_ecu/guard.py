"""The ECU shell's bus-security layer (docs/security.md), between supervision and the core.

Pure like the core (time and frames enter as values), owned by the node:

- **Plausibility across sources** (:class:`Plausibility`): a track whose frames pass E2E but
  contradict each other or the host is *implausible* and handed to the core as invalid
  (``ObjectTrack.valid`` False), with its own reason bit in ECU_DIAG page SECURITY:
  ``REL`` radar relative speed vs V2V speed minus host speed; ``GAP_RATE`` the change of the
  radar gap vs the radar relative speed; ``ACCEL`` V2V acceleration vs the change of V2V speed;
  ``STUCK`` the raw radar payload unchanged while the relative speed says the gap must move
  (radar tracks only: the radar's frame of a V2V-only track is its constant "no object").
  This catches replayed, stuck and forged-but-valid frames.
- **Foreign sender** of the ECU's own IDs with a *valid* E2E CRC (someone can command the
  actuators): ``FOREIGN_FRAMES`` such frames within ``FOREIGN_WINDOW_S`` latch a lockout until
  the process restarts (panda's relay-malfunction model): disengaged, takeover request.
- **Bus disturbance**: an input the core needs is invalid because of the E2E window (bad
  frames, not silence): its own degraded state. The shell commands the minimal-risk reaction
  (below) with a takeover request instead of letting the core fall to FAULT and brake to a
  standstill, and when the bus is clean again for ``CLEAN_CYCLES`` the controller restarts
  (it re-engages as from OFF, at any speed, when the driver still has the system on).
- **Minimal-risk reaction** (:class:`SafeReaction`): throttle closed; the brake only as far as
  the situation requires: the Lo track and host state as they are while their own frames are
  clean (a flood on the driver inputs says nothing about the radar), else the last valid Lo
  track extrapolated (an unobserved leader
  is assumed to brake at the envelope's hard deceleration until it stops, or harder if it was
  already; the host integrates its own command), its required
  deceleration (``envelope.required_decel``) capped at the hard deceleration; on a free road
  that is coasting. ISO 26262 reasoning: the safe state of a highway ACC whose inputs are
  untrusted is the driver in control with the vehicle in a controllable state, not a standstill
  in a live lane (which is a hazard for the traffic behind, the Rd/Ro vehicles).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace
from enum import IntFlag
from operator import itemgetter

from lcacc_ecu.can import e2e
from lcacc_ecu.can.codec import MessageSpec
from lcacc_ecu.can.supervision import Supervisor
from lcacc_ecu.core.envelope import command_limits, required_decel
from lcacc_ecu.core.params import Params
from lcacc_ecu.core.types import (
    ROLES,
    AebStage,
    Degraded,
    Inputs,
    Mode,
    ObjectTrack,
    Outputs,
    Role,
    Source,
)

REL_TOL_MPS = 2.0  # REL: |rel - (v_v2v - v_host)| beyond this ... (noise 0.2 m/s std, 0.1 s lag)
ACCEL_TOL_MPS2 = 1.5  # ACCEL: |mean a_v2v - dv/dt| over the window beyond this
GAP_RATE_TOL_MPS = 3.0  # GAP_RATE: |dgap/dt - mean rel| over the window (gap noise 0.5 m std)
PLAUSIBILITY_WINDOW = 20  # fresh frames (1 s at 50 ms) over which rates are compared
PERSIST = 5  # ... for this many fresh frames in a row before a track is implausible
STUCK_FRAMES = 20  # STUCK: identical raw radar payload for this many frames (1 s) ...
STUCK_MIN_REL_MPS = 0.5  # ... while |rel speed| says the gap moves >= 0.5 m in that time
GAP_SATURATED_M = 249.0  # OBJ_xx_GAP saturates at 250 m: beyond, the gap reads constant
RECOVER_FRAMES = 10  # an implausible track is plausible again after this many good frames
FOREIGN_FRAMES = 2  # CRC-valid frames of an ECU ID within the window latch the lockout
FOREIGN_WINDOW_S = 1.0
DISTURBED_BAD_FRAMES = 2  # bad frames in the E2E window of an invalid, fresh needed input
FRESH_S = 0.06  # a good frame of it this recently: its real stream still arrives (50 ms cycle)
CLEAN_CYCLES = 10  # bus disturbance over after 0.5 s without any E2E trip on needed inputs
#: Inputs whose E2E trip is a bus disturbance that the core would answer with FAULT/degraded.
NEEDED = ("HOST_STATE", "DRIVER_INPUTS", "OBJ_LO", "V2V_LO")


class Implausible(IntFlag):
    """Reason bits per role (ECU_DIAG.IMPLAUSIBLE bit 4*role + reason index)."""

    REL = 1
    GAP_RATE = 2
    ACCEL = 4
    STUCK = 8


_REL, _ACC = itemgetter(2), itemgetter(4)  # a window sample's rel speed and V2V acceleration
#: (bit, its value, fresh frames in a row that make it persistent), in Implausible's order
_BITS = tuple((bit, int(bit), 1 if bit is Implausible.STUCK else PERSIST) for bit in Implausible)


@dataclass
class _RoleState:
    object_id: int | None = None
    samples: deque[tuple[float, float, float, float, float]] = field(
        default_factory=lambda: deque(maxlen=PLAUSIBILITY_WINDOW))  # t, gap, rel, v2v, a2v
    last_payload: bytes | None = None
    same_payload: int = 0
    bad_run: dict[int, int] = field(default_factory=dict)
    flags: Implausible = field(default_factory=lambda: Implausible(0))
    good_run: int = 0


class Plausibility:
    """Cross-source checks of the four tracks; :meth:`apply` invalidates implausible ones."""

    def __init__(self) -> None:
        self._roles = {r: _RoleState() for r in Role}
        self.events: dict[str, int] = {}

    def payload(self, role: Role, data: bytes | bytearray) -> None:
        """An accepted OBJ_xx frame: the signal bytes (without CRC and counter)."""
        s = self._roles[role]
        body = bytes(data[1:]) if len(data) > 1 else b""
        body = bytes([body[0] & 0xF0, *body[1:]]) if body else body
        if body == s.last_payload:
            s.same_payload += 1
        else:
            s.last_payload, s.same_payload = body, 0

    def _check(self, role: Role, t: ObjectTrack, v_host: float, now_s: float) -> Implausible:
        s = self._roles[role]
        if not (t.present and t.valid):
            s.samples.clear()
            s.object_id = None
            return Implausible(0)
        if s.object_id != t.object_id:
            s.samples.clear()
            s.object_id = t.object_id
            s.same_payload = 0
        s.samples.append((now_s, t.gap_m, t.rel_speed_mps, t.speed_mps, t.accel_mps2))
        found = Implausible(0)
        if abs(t.rel_speed_mps - (t.speed_mps - v_host)) > REL_TOL_MPS:
            found |= Implausible.REL
        in_range = 0.0 < t.gap_m < GAP_SATURATED_M  # a saturated gap cannot move
        closing = -1.0 if role in (Role.RO, Role.RD) else 1.0  # rear gaps shrink as rel > 0
        if len(s.samples) == PLAUSIBILITY_WINDOW and in_range and s.samples[0][1] > 0.0:
            t0, g0, _, v0, _ = s.samples[0]
            dt = now_s - t0
            if dt > 0:
                # map(itemgetter): the same sums in the same order, without a generator
                mean_rel = sum(map(_REL, s.samples)) / len(s.samples)
                mean_acc = sum(map(_ACC, s.samples)) / len(s.samples)
                if abs((t.gap_m - g0) / dt - closing * mean_rel) > GAP_RATE_TOL_MPS:
                    found |= Implausible.GAP_RATE
                if abs((t.speed_mps - v0) / dt - mean_acc) > ACCEL_TOL_MPS2 and t.speed_mps > 0.5:
                    found |= Implausible.ACCEL
        # the radar's own frames only: a V2V-only track's radar frame is the constant "no
        # object", which is no frozen sensor (issue 30: a leader beyond the front radar's or an
        # Rd beyond the rear radar's range was thrown away as STUCK)
        if s.same_payload >= STUCK_FRAMES and abs(t.rel_speed_mps) >= STUCK_MIN_REL_MPS \
                and in_range and t.source & Source.RADAR:
            found |= Implausible.STUCK
        return found

    def update(self, inputs: Inputs, now_s: float, fresh: dict[Role, bool]) -> None:
        """Advance the checks with this cycle's tracks (only roles with a fresh frame)."""
        v_host = inputs.host.speed_mps if inputs.host.valid else math.nan
        for role in ROLES:
            if not fresh.get(role) or not math.isfinite(v_host):
                continue
            s = self._roles[role]
            now = int(self._check(role, _track(inputs, role), v_host, now_s))
            persistent = 0  # plain ints here: IntFlag arithmetic costs ~1 us an operation
            for bit, value, frames in _BITS:
                run = s.bad_run[bit] = s.bad_run.get(bit, 0) + 1 if now & value else 0
                if run >= frames:
                    persistent |= value
            if persistent:
                if not s.flags:
                    for bit, value, _ in _BITS:
                        if persistent & value:
                            key = f"{role.name}.{bit.name}"
                            self.events[key] = self.events.get(key, 0) + 1
                s.flags |= persistent
                s.good_run = 0
            elif s.flags:
                s.good_run += 1
                if s.good_run >= RECOVER_FRAMES:
                    s.flags = Implausible(0)

    def flags(self, role: Role) -> Implausible:
        return self._roles[role].flags

    @property
    def mask(self) -> int:
        return sum(int(self._roles[r].flags) << (4 * int(r)) for r in ROLES)

    def apply(self, inputs: Inputs) -> Inputs:
        """``inputs`` with every implausible track marked invalid."""
        changes = {}
        for role in ROLES:
            if self._roles[role].flags:
                name = role.name.lower()
                changes[name] = replace(getattr(inputs, name), valid=False)
        return replace(inputs, **changes) if changes else inputs


def _track(inputs: Inputs, role: Role) -> ObjectTrack:
    return getattr(inputs, role.name.lower())


class ForeignSender:
    """Frames of the ECU's own IDs seen on the bus: the lockout latch."""

    def __init__(self, specs: dict[int, MessageSpec]) -> None:
        self._specs = specs
        self._valid_times: deque[float] = deque()
        self.latched_at_s: float | None = None
        self.valid_frames = 0  # CRC-valid foreign frames (forged commands)
        self.corrupt_frames = 0  # foreign frames with a bad CRC (noise, a flood)

    @property
    def latched(self) -> bool:
        return self.latched_at_s is not None

    def frame(self, arbitration_id: int, data: bytes | bytearray, now_s: float) -> None:
        spec = self._specs.get(arbitration_id)
        ok = (spec is not None and len(data) == spec.length and spec.data_id is not None
              and e2e.crc_ok_id(bytes(data), spec.data_id))
        if not ok:
            self.corrupt_frames += 1
            return
        self.valid_frames += 1
        times = self._valid_times
        times.append(now_s)
        while times and now_s - times[0] > FOREIGN_WINDOW_S:
            times.popleft()
        if len(times) >= FOREIGN_FRAMES and self.latched_at_s is None:
            self.latched_at_s = now_s


@dataclass
class _Situation:
    t_s: float
    gap_m: float | None  # None: no leader
    v_lead: float
    a_lead: float


class SafeReaction:
    """The minimal-risk command: throttle 0, the brake the last valid situation requires."""

    def __init__(self, params: Params) -> None:
        from lcacc_ecu.core.inverse import InverseModel

        self.p = params
        self._inverse = InverseModel(params.vehicle)
        self._travel = 0.0  # host travel since the last valid situation (m)
        self._last: _Situation | None = None
        self._v_host = 0.0
        self._gear = 0
        self._a = 0.0  # last commanded a_des
        self._t: float | None = None
        self.active_since_s: float | None = None

    def observe(self, inputs: Inputs, trusted: bool, outputs: Outputs | None) -> None:
        """A cycle with trusted inputs: remember the situation (and the core's command)."""
        if not trusted:
            return
        lo = inputs.lo
        if inputs.host.valid:
            self._v_host, self._gear = inputs.host.speed_mps, inputs.host.gear
        self._t = inputs.t_s
        if lo.valid and lo.present:
            self._last = _Situation(inputs.t_s, lo.gap_m, lo.speed_mps, lo.accel_mps2)
        elif lo.valid:
            self._last = _Situation(inputs.t_s, None, 0.0, 0.0)
        if outputs is not None:
            self._a = outputs.a_des_mps2

    def command(self, inputs: Inputs, host_trusted: bool,
                lo_trusted: bool | None = None) -> tuple[float, float, float]:
        """(a_des, throttle, brake) this cycle. ``host_trusted`` / ``lo_trusted`` (default: as
        the host): the current host state / Lo track is usable - a lockout with a clean bus,
        or, in a bus disturbance, an input whose own frames are clean - and is used when valid;
        otherwise the last valid situation is extrapolated. A trusted, valid Lo also becomes
        the last valid situation, so an extrapolation starts from the newest picture."""
        p = self.p
        t = inputs.t_s
        lo_trusted = host_trusted if lo_trusted is None else lo_trusted
        dt = p.timing.T if self._t is None else max(0.0, t - self._t)
        self._t = t
        if host_trusted and inputs.host.valid:
            self._v_host, self._gear = inputs.host.speed_mps, inputs.host.gear
        else:
            self._v_host = max(0.0, self._v_host + self._a * dt)
        need = 0.0
        observed = lo_trusted and inputs.lo.valid
        if observed:
            lo = inputs.lo
            if lo.present:
                need = required_decel(lo.gap_m, self._v_host, lo.speed_mps, lo.accel_mps2,
                                      p.envelope.min_gap_m)
                self._last = _Situation(t, lo.gap_m, lo.speed_mps, lo.accel_mps2)
            else:
                self._last = _Situation(t, None, 0.0, 0.0)
        elif self._last is not None and self._last.gap_m is not None:
            # the leader is unobserved from here: assume it may brake as hard as a car may
            # (the envelope's hard deceleration) unless it was braking harder already
            s = replace(self._last, a_lead=min(self._last.a_lead, -p.envelope.hard_decel_mps2))
            age = max(0.0, t - s.t_s)
            # leader: constant acceleration until it stops; host: its own speed (integrated)
            v_l = max(0.0, s.v_lead + s.a_lead * age)
            stops = s.a_lead < 0 and s.v_lead + s.a_lead * age <= 0
            t_move = -s.v_lead / s.a_lead if stops else age
            x_l = s.v_lead * t_move + 0.5 * s.a_lead * t_move * t_move
            assert s.gap_m is not None  # a leader was seen (the branch's condition)
            gap = s.gap_m + x_l - self._travel
            need = required_decel(gap, self._v_host, v_l, s.a_lead if v_l > 0 else 0.0,
                                  p.envelope.min_gap_m)
        # the host's travel since the last valid picture (none since one taken now)
        self._travel = 0.0 if observed else self._travel + self._v_host * dt
        hard = p.envelope.hard_decel_mps2
        target = -min(need, hard) if need > 0 else 0.0
        limits = command_limits(self._v_host, p.envelope)
        jerk = p.envelope.hard_jerk_mps3 if need > limits.decel_mps2 else limits.jerk_mps3
        du = jerk * p.timing.T
        if target == 0.0:
            a = min(self._a + du, 0.0) if self._a < 0 else 0.0  # release the brake gently
        else:
            a = self._a + min(max(target - self._a, -du), du)
        self._a = a
        brake = 0.0
        if a < self._inverse.coast_accel(self._v_host, self._gear):
            brake = self._inverse.brake_only(a, self._v_host, self._gear)
        return a, 0.0, brake

    def start(self, t_s: float) -> None:
        if self.active_since_s is None:
            self.active_since_s = t_s
            self._travel = 0.0
            if self._last is not None:
                self._travel = self._v_host * max(0.0, t_s - self._last.t_s)
            self._t = t_s

    def stop(self) -> None:
        self.active_since_s = None


ENGAGED = (Mode.CC, Mode.ACC, Mode.LCACC)


class SecurityReaction:
    """The shell's reaction over the core's outputs (module docstring): the foreign-sender
    lockout and the bus-disturbance hold, with the minimal-risk command of both."""

    def __init__(self, params: Params) -> None:
        self.safe = SafeReaction(params)
        self.core_mode = Mode.OFF  # the core's mode after the last cycle
        self.disturbed_since_s: float | None = None
        self.disturbances = 0
        self._clean = 0  # cycles in a row without a bad frame on a needed input
        self._engaged_mode = Mode.OFF  # the mode the hold reports (what was engaged)

    def restart(self, params: Params) -> None:
        """After a controller restart (UDS): the reaction starts over, its count stays."""
        self.safe = SafeReaction(params)
        self.core_mode = Mode.OFF
        self.disturbed_since_s = None
        self._clean = 0

    def apply(self, inputs: Inputs, outputs: Outputs, sup: Supervisor, foreign_latched: bool,
              fresh_s: float = FRESH_S) -> tuple[Outputs, bool]:
        """The outputs to send, and whether the bus just became clean after a disturbance (the
        caller restarts the controller, which resumes at any speed)."""
        t = inputs.t_s
        core_mode, was = outputs.mode, self.core_mode
        self.core_mode = core_mode
        if foreign_latched:  # lockout until restart: disengaged, takeover request
            self.safe.start(t)
            a, thr, brk = self.safe.command(inputs, host_trusted=True)
            return override(outputs, a, thr, brk, Mode.OFF), False
        # disturbed: a needed input tripped the E2E window, or is invalid with bad frames in it,
        # while its real stream still arrives (good frames, not timed out). A sender that only
        # sends bad frames is a sender fault: the core's FAULT policy (docs/faults.md) applies.
        # Entering needs an E2E trip (3 bad in 10) or 2 bad in the window of an invalid input,
        # with good frames still fresh; staying needs any bad frame in the window.
        tripped = disturbed = False
        for n in NEEDED:
            r = sup.get(n, t)
            if r.age_s > fresh_s or r.valid:
                continue
            bad = sup.bad_in_window(n)
            tripped = tripped or sup.e2e_tripped(n) or bad >= DISTURBED_BAD_FRAMES
            disturbed = disturbed or tripped or bad > 0
        if self.disturbed_since_s is None:
            if not (tripped and (was in ENGAGED or core_mode in ENGAGED)):
                self.safe.observe(inputs, trusted=True, outputs=outputs)
                return outputs, False
            self.disturbed_since_s = t
            self.disturbances += 1
            self._engaged_mode = was if was in ENGAGED else core_mode
            self._clean = 0
            self.safe.start(t)
        self._clean = 0 if disturbed else self._clean + 1
        # an input whose own frames are clean is as trustworthy as ever (a flood on the driver
        # inputs says nothing about the radar); one with bad frames in its window may be
        # replayed, so its last clean picture is extrapolated (issue 25: the leader, still
        # valid on the radar at 80 km/h, was extrapolated as braking at 7 m/s^2)
        clean = {n: not (sup.e2e_tripped(n) or sup.bad_in_window(n)) for n in NEEDED}
        a, thr, brk = self.safe.command(inputs, host_trusted=clean["HOST_STATE"],
                                        lo_trusted=clean["OBJ_LO"] and clean["V2V_LO"])
        out = override(outputs, a, thr, brk, self._engaged_mode)
        out = replace(out, degraded=int(outputs.degraded | Degraded.HOLD))
        if self._clean < CLEAN_CYCLES:
            return out, False
        self.disturbed_since_s = None  # the bus is clean again: the controller restarts
        self.safe.stop()
        self.core_mode = Mode.OFF
        return out, True


def override(outputs: Outputs, a_des: float, throttle: float, brake: float,
             mode: Mode) -> Outputs:
    """The core's outputs with the shell's minimal-risk command and a takeover request."""
    return replace(outputs, mode=mode, a_des_mps2=a_des, throttle_deg=throttle,
                   brake_pressure_pa=brake, takeover=True, valid=False, lambda_lo=0.0,
                   aeb=AebStage.OFF, aeb_demand_mps2=0.0,
                   lambda_ld=0.0, warning=False)
