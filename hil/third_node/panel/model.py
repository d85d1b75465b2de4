"""What the live panel shows, from the bus alone: one sample per plant step, the bus table.

A :class:`PanelModel` listens to every frame (python-can ``Listener``) and decodes the DBC's
messages with cantools. Each plant step closes one sample, at its HIL_SYNC (stamped with the
simulated time; the step's sensor frames come before it), or without a rig clock at each
HOST_STATE frame (the body's 20 Hz beat, stamped with wall time, one beat late): the
host, the four roles as the sensors report them with the distance each is held to (eq. 11
with the parameter set's THW/TTC; d_des = the ECU's time gap x v), the ECU's command, mode,
warning, takeover, weights and V2V health as its last frames said. Samples carry a sequence
number and stay in a ring of ``KEPT`` (10 minutes at 20 Hz): a client that was slow asks again
from its last number and loses nothing still in the ring.

Nothing here knows which ECU is on the bus: the panel works beside any device.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import can
import cantools

from hil.analysis.metrics import leader_safe_distance, rear_safe_distance
from hil.third_node.monitor import BusStatistics, expected_hz, rate_flag
from lcacc_ecu.can.codec import signals_of
from lcacc_ecu.can.contract import sync_decoder
from lcacc_ecu.can.dbc import load_database
from lcacc_ecu.core.params import Params
from lcacc_ecu.units import KMH_PER_MPS

KEPT = 12_000
ROLES = ("lo", "ld", "ro", "rd")
LEADERS = ("lo", "ld")
#: The sample's columns, in order (the page's data source has the same names).
COLUMNS = (
    "seq", "t_s", "v_host_kmh", "a_host_mps2", "set_speed_kmh", "time_gap_set_s",
    "turn_signal", "acc_main",
    *[f"gap_{r}_m" for r in ROLES], *[f"safe_{r}_m" for r in ROLES], "d_des_m",
    "v_lo_kmh", "v_ld_kmh",
    "a_des_mps2", "throttle_deg", "brake_mpa", "mode", "warning", "takeover",
    "w_lo", "w_ld", "w_cc", "lambda_lo", "lambda_ld", "v2v_age_lo_s", "v2v_loss_pct",
)
MODE_NAMES = ("OFF", "CC", "ACC", "LCACC", "FAULT")
DECODED = ("HOST_STATE", "DRIVER_INPUTS", "OBJ_LO", "OBJ_LD", "OBJ_RO", "OBJ_RD", "ECU_CMD",
           "ECU_STATUS", "ECU_WEIGHTS", "ECU_DIAG")


def _nan_to_none(x: float | None) -> float | None:
    return None if x is None or (isinstance(x, float) and not math.isfinite(x)) else x


class PanelModel(can.Listener):
    """Samples and bus statistics from the frames seen; thread-safe (a Notifier feeds it, the
    server reads it)."""

    def __init__(self, params: Params, db: cantools.database.Database | None = None,
                 now: Callable[[], float] = time.monotonic) -> None:
        self.db = db or load_database()
        self.params = params
        self.stats = BusStatistics(self.db, now)
        self._ids = {self.db.get_message_by_name(n).frame_id: n for n in DECODED}
        self._latest: dict[str, dict[str, float]] = {n: {} for n in DECODED}
        self._sync = sync_decoder()
        self._sim_s: float | None = None
        self._pending: float | None = None  # wall time of a HOST_STATE not yet sampled
        self._now = now
        self._t0 = now()
        self._lock = threading.Lock()
        self.samples: deque[dict[str, Any]] = deque(maxlen=KEPT)
        self.seq = 0  # samples made so far (the next one's number)
        self.undecodable = 0

    # -- frames ---------------------------------------------------------------------------
    def on_message_received(self, msg: can.Message) -> None:
        self.stats.on_message_received(msg)
        sync = self._sync(msg)
        if sync is not None:  # the rig's step: the sample of the frames before it closes here
            with self._lock:
                self._sim_s = sync[1]
                if self._pending is not None:
                    self._sample(self._sim_s)
            return
        name = self._ids.get(msg.arbitration_id)
        if name is None or msg.is_extended_id:
            return
        try:
            values = signals_of(self.db.get_message_by_frame_id(msg.arbitration_id), msg.data,
                                decode_choices=False)
        except Exception:  # a malformed frame: counted, never fatal (the table shows it too)
            self.undecodable += 1
            return
        with self._lock:
            self._latest[name].update(values)  # update: ECU_DIAG's pages
            if name == "HOST_STATE":
                # the previous beat had no sync after it: no rig clock, it goes on wall time
                # (one beat late, so that a rig's first step is not stamped twice)
                if self._pending is not None:
                    self._sample(self._pending - self._t0)
                self._pending = self._now()

    def _sample(self, t_s: float) -> None:
        L = self._latest
        host, driver, cmd, st = L["HOST_STATE"], L["DRIVER_INPUTS"], L["ECU_CMD"], L["ECU_STATUS"]
        w, diag = L["ECU_WEIGHTS"], L["ECU_DIAG"]
        v = float(host.get("HOST_STATE_SPEED", math.nan))
        safety = self.params.safety
        row: dict[str, Any] = {
            "seq": self.seq,
            "t_s": t_s,
            "v_host_kmh": v * KMH_PER_MPS, "a_host_mps2": host.get("HOST_STATE_ACCEL"),
            "set_speed_kmh": driver.get("SET_SPEED", math.nan) * KMH_PER_MPS,
            "time_gap_set_s": driver.get("DRIVER_INPUTS_TIME_GAP"),
            "turn_signal": driver.get("TURN_SIGNAL"), "acc_main": driver.get("ACC_MAIN"),
            "a_des_mps2": cmd.get("A_DES"), "throttle_deg": cmd.get("THROTTLE_ANGLE"),
            "brake_mpa": cmd.get("BRAKE_PRESSURE", math.nan) / 1e6,
            "mode": st.get("MODE"), "warning": st.get("WARNING"),
            "takeover": st.get("TAKEOVER"), "lambda_lo": st.get("LAMBDA_LO"),
            "lambda_ld": st.get("LAMBDA_LD"),
            "w_lo": w.get("W_LO"), "w_ld": w.get("W_LD"), "w_cc": w.get("W_CC"),
            "v2v_age_lo_s": diag.get("V2V_AGE_LO"), "v2v_loss_pct": diag.get("V2V_LOSS"),
        }
        for role in ROLES:
            obj = L[f"OBJ_{role.upper()}"]
            present = obj.get(f"OBJ_{role.upper()}_PRESENT") == 1
            gap = float(obj.get(f"OBJ_{role.upper()}_GAP", math.nan)) if present else math.nan
            rel = float(obj.get(f"OBJ_{role.upper()}_REL_SPEED", math.nan)) if present \
                else math.nan
            thw, ttc = getattr(safety, f"thw_{role}"), getattr(safety, f"ttc_{role}")
            safe = (leader_safe_distance if role in LEADERS else rear_safe_distance)
            other = v + rel  # the role's speed; eq. 11 takes (follower, leader) speeds
            args = (v, other) if role in LEADERS else (other, v)
            row[f"gap_{role}_m"] = gap
            row[f"safe_{role}_m"] = float(safe(*args, thw, ttc)) if present else math.nan
            if role in LEADERS:
                row[f"v_{role}_kmh"] = (v + rel) * KMH_PER_MPS
        tau = st.get("ECU_STATUS_TIME_GAP")
        row["d_des_m"] = tau * v if tau is not None and math.isfinite(row["gap_lo_m"]) \
            else math.nan
        self.samples.append({k: _nan_to_none(row.get(k)) for k in COLUMNS})
        self.seq += 1
        self._pending = None

    # -- readers --------------------------------------------------------------------------
    def since(self, seq: int, limit: int = 2000) -> tuple[int, list[dict[str, Any]]]:
        """(the first number returned, the samples from ``seq`` on, at most ``limit``); a
        number older than the ring gives its oldest."""
        with self._lock:
            if not self.samples:
                return self.seq, []
            first = self.samples[0]["seq"]
            start = max(seq, first)
            skip = start - first
            out = [self.samples[i] for i in range(skip, min(len(self.samples), skip + limit))]
            return start, out

    def bus_table(self) -> list[dict[str, Any]]:
        """One row per message (per page): ID, name, rate vs the DBC, age, E2E errors."""
        self.stats.roll()
        now = self._now()
        out = []
        for key in sorted(self.stats.rows, key=lambda k: (k[0], -1 if k[1] is None else k[1])):
            frame_id, page = key
            st = self.stats.rows[key]
            try:
                m = self.db.get_message_by_frame_id(frame_id)
            except KeyError:
                name, want, crc, cnt = "(unknown)", None, None, None
            else:
                name, want = m.name, expected_hz(m)
                crc, cnt = self.stats.e2e_errors(m.name)
                if page is not None:
                    name = f"{name}[{page}]"
            out.append({"id": f"0x{frame_id:03X}", "name": name,
                        "rate_hz": round(st.rate_hz, 1),
                        "dbc_hz": None if want is None else round(want, 1),
                        "off": rate_flag(st.rate_hz, want) == "!",
                        "age_ms": round((now - st.last_rx) * 1e3), "crc": crc, "counter": cnt,
                        "frames": st.total})
        return out
