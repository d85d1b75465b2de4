"""Encode and decode frames of the contract: SI values in and out, scaling only here.

Producer side: :class:`Encoder` (one per sending node) encodes a message from physical values,
fills the 4-bit alive counter (one per message, wrapping 0..15) and the E2E profile 2 CRC.
:meth:`Encoder.encode` validates everything (cantools' strict mode: ranges, missing and unknown
signals); :meth:`Encoder.encode_in_range` is the per-frame fast path for callers that already
saturated every value to its DBC range (the contract's producers), so cantools' per-call range
validation would only re-check what is known; both give the same bytes.

Consumer side: :func:`message_specs` precomputes, per frame ID, what the receive supervision
needs (length, E2E, cycle time, raw bounds per signal); :func:`decode_raw`,
:func:`range_violation` and :func:`to_physical` split decoding so that the range check works on
raw integers (no float rounding at the bounds: cantools does not range-check on decode);
:func:`checked_physical` does the range check and the scaling in one pass.
:func:`decode` is the unchecked decode of one frame (tests, tools).

Names: raw values (:func:`decode_raw`, :func:`range_violation`) are keyed by DBC signal name,
as cantools decodes them; physical values (:func:`to_physical`, :func:`checked_physical`,
:func:`decode`, :class:`Encoder`) by field name, the contract's vocabulary
(:mod:`lcacc_ecu.can.names`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

import can
from cantools.database.can import Database, Message, Signal

from lcacc_ecu.can import e2e
from lcacc_ecu.can.dbc import cycle_time_s, load_database
from lcacc_ecu.can.names import field_name

#: Distance from half-way between two raw steps, in steps, within which a value counts as a
#: rounding tie (:func:`untied`): far above the last-bit differences between CPUs (~1e-13
#: relative), far below any resolution that matters.
TIE_WIDTH = 1e-6


def untied(value: float, scale: float, offset: float = 0.0) -> float:
    """``value``, or, when it lies within :data:`TIE_WIDTH` steps of half-way between two raw
    steps (``raw * scale + offset``), the even one of them: what ``round`` gives an exact tie, now
    whatever the value's last bits are. For values computed through BLAS (the MPC's
    command), whose last bits differ per CPU: the jerk ramp lands on half-way points by
    construction (4 steps of 0.11875 m/s^2 are 0.475, half of A_DES's 0.01 resolution),
    and a bare round would put them one step apart on two machines."""
    if not math.isfinite(value):
        return value
    steps = (value - offset) / scale
    below = math.floor(steps)
    if abs(steps - below - 0.5) >= TIE_WIDTH:
        return value
    return (below if below % 2 == 0 else below + 1) * scale + offset


class EncodeError(ValueError):
    """A message could not be encoded; the text names the message and the offending signal."""


@dataclass(frozen=True, slots=True)
class SignalSpec:
    """Raw bounds and the linear scaling of one signal."""

    name: str  # the DBC signal name
    field: str  # what the code calls it (lcacc_ecu.can.names)
    scale: float
    offset: float
    raw_min: int | float
    raw_max: int | float
    identity: bool  # scale 1, offset 0: keep the raw integer


@dataclass(frozen=True, slots=True)
class MessageSpec:
    """What receive supervision needs to know about one consumed message."""

    message: Message
    name: str
    frame_id: int
    length: int
    protected: bool  # E2E profile 2: CRC + alive counter
    cycle_s: float | None  # None: event message (no timeout, no counter sequence check)
    signals: Mapping[str, SignalSpec]  # by DBC signal name, as cantools decodes
    data_id: int | None = None  # e2e.fixed_data_id: CRC from the ID alone (None: use message)
    unpack: tuple[_Bits, ...] | None = None  # plain message: :func:`_layout`, for decode_raw
    # plain message: each signal's bits with its spec, for :func:`unpack_checked`
    checked: tuple[tuple[_Bits, SignalSpec], ...] | None = None
    # multiplexed message: :func:`page_layouts` by DBC name, for decode_raw
    pages: tuple[Pages, _Bits] | None = None


def _signal_spec(message: Message, name: str) -> SignalSpec:
    sig = message.get_signal_by_name(name)
    field = field_name(message, name)
    scale, offset = float(sig.scale), float(sig.offset)
    reserved = field in (e2e.CRC_SIGNAL, e2e.COUNTER_SIGNAL)
    if reserved or sig.minimum is None:
        lo: int | float = -math.inf
    else:
        lo = round((sig.minimum - offset) / scale)
    if reserved or sig.maximum is None:
        hi: int | float = math.inf
    else:
        hi = round((sig.maximum - offset) / scale)
    return SignalSpec(name, field, scale, offset, lo, hi, scale == 1.0 and offset == 0.0)


def spec_of(message: Message) -> MessageSpec:
    """Precompute the :class:`MessageSpec` of a cantools message."""
    signals = {s.name: _signal_spec(message, s.name) for s in message.signals}
    unpack = _layout(message)
    return MessageSpec(
        message=message,
        name=message.name,
        frame_id=message.frame_id,
        length=message.length,
        protected=e2e.is_protected(message),
        cycle_s=cycle_time_s(message),
        signals=signals,
        data_id=e2e.fixed_data_id(message),
        unpack=unpack,
        checked=None if unpack is None else tuple((b, signals[b.name]) for b in unpack),
        pages=page_layouts(message, by_field=False),
    )


@functools.cache
def _default_specs() -> dict[int, MessageSpec]:
    return {m.frame_id: spec_of(m) for m in load_database().messages}


def message_specs(db: Database | None = None) -> dict[int, MessageSpec]:
    """Frame ID -> :class:`MessageSpec` for every message of ``db`` (default: the contract)."""
    if db is None:
        return _default_specs()
    return {m.frame_id: spec_of(m) for m in db.messages}


def signals_of(message: Message, data: bytes | bytearray, **options: Any) -> dict[str, Any]:
    """``message.decode(data, **options)`` as the mapping it is for every message of the
    contract (cantools returns a list only for AUTOSAR container messages; the DBC has none)."""
    values = message.decode(bytes(data), **options)
    if not isinstance(values, Mapping):
        raise TypeError(f"{message.name} decodes as a container message, not signals")
    return dict(values)


def decode_raw(spec: MessageSpec, data: bytes | bytearray) -> dict[str, int]:
    """Raw integer values by DBC signal name, of a frame of the right length: what cantools'
    ``decode(decode_choices=False, scaling=False)`` gives (it is called for multiplexed or
    big-endian messages, and raises its DecodeError). A plain message is unpacked here from
    one little-endian integer: a third of the receive path's cost was cantools' decode."""
    layout = spec.unpack
    word = int.from_bytes(data, "little")
    if layout is None and spec.pages is not None:  # the page the selector names, if any
        pages, sel = spec.pages
        layout = pages.get((word >> sel.start) & sel.mask)
    if layout is None:
        return spec.message.decode(data, decode_choices=False, scaling=False)  # type: ignore[return-value, arg-type]
    out: dict[str, int] = {}
    for b in layout:
        raw = (word >> b.start) & b.mask
        out[b.name] = raw - (b.mask + 1) if raw > b.raw_max else raw  # sign bit set
    return out


def unpack_checked(spec: MessageSpec, data: bytes | bytearray) -> dict[str, float] | None:
    """``checked_physical(spec, decode_raw(spec, data))`` of a plain message (``spec.checked``
    set) in one pass over its signals: the receive path's per-frame decode."""
    word = int.from_bytes(data, "little")
    out: dict[str, float] = {}
    for b, s in spec.checked:  # type: ignore[union-attr]
        raw = (word >> b.start) & b.mask
        if raw > b.raw_max:  # sign bit set
            raw -= b.mask + 1
        if raw < s.raw_min or raw > s.raw_max:
            return None
        out[s.field] = raw if s.identity else raw * s.scale + s.offset
    return out


def range_violation(spec: MessageSpec, raw: Mapping[str, int]) -> str | None:
    """DBC name of the first signal whose raw value lies outside its [min, max], else None."""
    signals = spec.signals
    for name, value in raw.items():
        s = signals[name]
        if value < s.raw_min or value > s.raw_max:
            return name
    return None


def checked_physical(spec: MessageSpec, raw: Mapping[str, int]) -> dict[str, float] | None:
    """:func:`to_physical` if :func:`range_violation` finds nothing, else None (one pass)."""
    signals = spec.signals
    out: dict[str, float] = {}
    for name, value in raw.items():
        s = signals[name]
        if value < s.raw_min or value > s.raw_max:
            return None
        out[s.field] = value if s.identity else value * s.scale + s.offset
    return out


def to_physical(spec: MessageSpec, raw: Mapping[str, int]) -> dict[str, float]:
    """Physical (SI) values by field name, scaled exactly as cantools scales."""
    signals = spec.signals
    out: dict[str, float] = {}
    for name, value in raw.items():
        s = signals[name]
        out[s.field] = value if s.identity else value * s.scale + s.offset
    return out


def decode(
    msg: can.Message, db: Database | None = None, *, choices: bool = False
) -> tuple[str, dict[str, object]]:
    """Unchecked decode: (message name, physical values by field name); KeyError if unknown.

    No CRC, counter or range check; a short or long frame decodes as far as it goes.
    """
    db = db or load_database()
    try:
        message = db.get_message_by_frame_id(msg.arbitration_id)
    except KeyError:
        raise KeyError(f"unknown frame ID 0x{msg.arbitration_id:03X}") from None
    values = signals_of(message, msg.data, decode_choices=choices, scaling=True,
                        allow_truncated=True, allow_excess=True)
    return message.name, {field_name(message, k): v for k, v in values.items()}


def _plain(name: str, signal: str, value: object) -> int | float:
    """bool/IntEnum/int/float -> a finite number cantools accepts."""
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise EncodeError(f"{name}.{signal}: value must be finite (got {value!r})")
        return value
    raise EncodeError(f"{name}.{signal}: value must be a number (got {value!r})")


@dataclass(frozen=True, slots=True)
class _Bits:
    """Where one signal's raw value goes in the frame (little-endian, not multiplexed)."""

    name: str  # the DBC signal name
    to_raw: Callable[[float], int | float]  # cantools' own scaling and rounding
    start: int
    mask: int
    raw_min: int
    raw_max: int


_Saturate = tuple[tuple[_Bits, float, float], ...]
_T = TypeVar("_T")


@dataclass(frozen=True, slots=True)
class _Plan:
    """What the encoder needs of one message, looked up once instead of on every frame."""

    message: Message
    frame_id: int
    protected: bool
    data_id: int | None  # e2e.fixed_data_id
    signal_of: Mapping[str, str]  # field name -> DBC signal name
    # the packer's bits by field name (None: cantools packs: big-endian or float signals); a
    # multiplexed message has one per page, keyed by its selector's value
    pack: tuple[_Bits, ...] | None
    pages: Mapping[int, tuple[_Bits, ...]] | None = None
    selector: str | None = None  # the field of a multiplexed message's page selector
    # field -> its DBC (minimum, maximum), for :meth:`Encoder.encode_saturated`
    bounds: Mapping[str, tuple[float, float]] = dataclasses.field(default_factory=dict)
    # a plain message with a range for every caller field: (bits, lo, hi) of each, for the
    # one-pass saturate-and-pack path (None: saturate, then encode_in_range); a multiplexed
    # message has them per page, keyed by its selector's value
    saturate: _Saturate | None = None
    saturate_pages: Mapping[int, _Saturate] | None = None


def _bits(s: Signal, name: str) -> _Bits | None:
    """Where signal ``s`` goes, under ``name``; None for a big-endian or float signal."""
    if s.byte_order != "little_endian" or s.conversion.is_float:
        return None
    mask = (1 << s.length) - 1
    lo, hi = (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if s.is_signed else (0, mask)
    return _Bits(name, s.conversion.numeric_scaled_to_raw, s.start, mask, lo, hi)


def _layout(message: Message, by_field: bool = False) -> tuple[_Bits, ...] | None:
    """The bit placement of a plain message's signals, keyed by DBC name (for
    :func:`decode_raw`) or by field (for the packer), in cantools' order; None for a
    multiplexed message or a big-endian or float signal."""
    if message.is_multiplexed():
        return None
    bits = [_bits(s, field_name(message, s.name) if by_field else s.name)
            for s in message.signals]
    return None if None in bits else tuple(b for b in bits if b is not None)


Pages = dict[int, tuple[_Bits, ...]]


def page_layouts(message: Message, by_field: bool) -> tuple[Pages, _Bits] | None:
    """A multiplexed message's bits per page (keyed by field or by DBC name), and its
    selector's: the unmultiplexed signals, then the page's, in cantools' order (its codec's:
    what its encode packs and its decode returns for that selector value). None for a plain
    message, nested multiplexing, or a big-endian or float signal (cantools does those)."""
    selectors = [s for s in message.signals if s.is_multiplexer]
    if len(selectors) != 1 or any(s.multiplexer_signal not in (None, selectors[0].name)
                                  for s in message.signals):
        return None
    bits = {s.name: _bits(s, field_name(message, s.name) if by_field else s.name)
            for s in message.signals}
    if None in bits.values():
        return None
    top = [bits[s.name] for s in message.signals if s.multiplexer_signal is None]
    pages: dict[int, list[_Bits | None]] = {}
    for s in message.signals:
        for page in s.multiplexer_ids or ():
            pages.setdefault(page, list(top)).append(bits[s.name])
    selector = bits[selectors[0].name]
    assert selector is not None
    return {k: tuple(b for b in v if b is not None) for k, v in pages.items()}, selector


def _pack(layout: tuple[_Bits, ...], signals: Mapping[str, int | float], length: int
          ) -> bytes | None:
    """The payload cantools' ``Message.encode(scaling=True, padding=False, strict=False)``
    gives, as one integer of little-endian bit fields; None when a signal is missing or its
    raw value does not fit (cantools then raises the error it names)."""
    word = 0
    for b in layout:
        value = signals.get(b.name)
        if value is None:
            return None
        raw = b.to_raw(value)
        if not b.raw_min <= raw <= b.raw_max:
            return None
        word |= (int(raw) & b.mask) << b.start
    return word.to_bytes(length, "little")


def _plan_of(message: Message) -> _Plan:
    muxed = page_layouts(message, by_field=True)
    pack = _layout(message, by_field=True)
    bounds = {field_name(message, s.name): (s.minimum, s.maximum) for s in message.signals
              if s.minimum is not None and s.maximum is not None}
    protected = e2e.is_protected(message)
    data_id = e2e.fixed_data_id(message)

    def saturating(layout: tuple[_Bits, ...] | None) -> _Saturate | None:
        """(bits, lo, hi) of each caller field of ``layout``, if each has a DBC range."""
        caller = [b for b in layout or () if b.name not in (e2e.CRC_SIGNAL, e2e.COUNTER_SIGNAL)]
        return tuple((b, *bounds[b.name]) for b in caller) \
            if layout is not None and all(b.name in bounds for b in caller) \
            and (not protected or data_id is not None) else None

    pages = None
    if muxed is not None:
        pages = {k: fields for k, layout in muxed[0].items()
                 if (fields := saturating(layout)) is not None}
    return _Plan(message, message.frame_id, protected, data_id,
                 {field_name(message, s.name): s.name for s in message.signals},
                 pack, pages=muxed[0] if muxed else None,
                 selector=muxed[1].name if muxed else None, bounds=bounds,
                 saturate=saturating(pack), saturate_pages=pages)


def _page(pages: Mapping[int, _T], selector: object) -> _T | None:
    """The entry of the page a selector value names (a finite number, truncated), else None."""
    if isinstance(selector, (int, float)) and selector == selector \
            and abs(selector) != math.inf:
        return pages.get(int(selector))
    return None


def _page_fields(plan: _Plan, values: Mapping[str, float]) -> _Saturate | None:
    """The one-pass fields of the page ``values`` select, as :meth:`Encoder._encode` picks it
    from the saturated selector; None where that path is not taken."""
    assert plan.saturate_pages is not None and plan.selector is not None
    page, bounds = values.get(plan.selector), plan.bounds.get(plan.selector)
    if page is None or bounds is None:
        return None
    lo, hi = bounds
    v = float(page)
    return _page(plan.saturate_pages, lo if v < lo else (hi if v > hi else v))


class Encoder:
    """Encodes frames of one sending node; keeps that node's alive counter per message."""

    def __init__(self, db: Database | None = None) -> None:
        self._db = db or load_database()
        self._counters: dict[str, int] = {}
        self._plans: dict[str, _Plan] = {}

    @property
    def db(self) -> Database:
        return self._db

    @property
    def counters(self) -> dict[str, int]:
        """Next alive counter value per message name (copy)."""
        return dict(self._counters)

    def _plan(self, name: str) -> _Plan:
        plan = self._plans.get(name)
        if plan is None:  # KeyError for an unknown name, as get_message_by_name raises it
            plan = self._plans[name] = _plan_of(self._db.get_message_by_name(name))
        return plan

    def encode(self, name: str, signals: Mapping[str, object]) -> can.Message:
        """Encode ``name`` from physical values by field name (lcacc_ecu.can.names); fills
        COUNTER and CRC of protected messages.

        Raises :class:`EncodeError` for a missing, unknown, non-finite or out-of-range signal
        value, KeyError for an unknown message name.
        """
        plan = self._plan(name)
        data = {k: _plain(name, k, v) for k, v in signals.items()}
        return self._encode(plan, name, data, strict=True)

    def encode_in_range(self, name: str, values: Mapping[str, float]) -> can.Message:
        """:meth:`encode` for numbers the caller already saturated to their DBC ranges.

        Skips cantools' per-call range validation (the saturation guarantees it) but still
        rejects NaN, unknown, missing and reserved (COUNTER/CRC) signals with
        :class:`EncodeError`. A value outside its range is the caller's bug: it is not
        detected here (cantools then encodes it, or fails if it does not fit the bits).
        """
        plan = self._plan(name)
        for k, v in values.items():
            if v != v:  # NaN: saturation passes it through, it must not reach the bus
                raise EncodeError(f"{name}.{k}: value must be finite (got {v!r})")
        return self._encode(plan, name, values, strict=False)

    def encode_saturated(self, name: str, values: Mapping[str, float]) -> can.Message:
        """Encode ``values`` saturated to their signals' DBC ranges (``min(max(v, lo), hi)``;
        a NaN stays NaN and is rejected): what a producer of physical values sends, clamped
        rather than refused. A plain message is clamped and packed in one pass (the per-frame
        path: every frame the rig and the ECU send); anything else, or anything that pass
        cannot take (a missing signal, a raw value that does not fit), is saturated and
        given to :meth:`encode_in_range`, with its errors. KeyError for a field without a
        DBC range (or unknown)."""
        plan = self._plan(name)
        fields = plan.saturate if plan.saturate_pages is None else _page_fields(plan, values)
        if fields is not None and len(values) == len(fields):
            word = 0
            for b, lo, hi in fields:
                v = values.get(b.name)
                if v is None:
                    break
                v = float(v)
                v = lo if v < lo else (hi if v > hi else v)  # min/max calls cost more
                if v != v:
                    raise EncodeError(f"{name}.{b.name}: value must be finite (got {v!r})")
                raw = b.to_raw(v)
                if not b.raw_min <= raw <= b.raw_max:
                    break
                word |= (int(raw) & b.mask) << b.start
            else:
                return self._frame(plan, name, word)
        bounds = plan.bounds
        clamped: dict[str, float] = {}
        for field, value in values.items():
            lo, hi = bounds[field]
            v = float(value)
            clamped[field] = lo if v < lo else (hi if v > hi else v)
        return self.encode_in_range(name, clamped)

    def _frame(self, plan: _Plan, name: str, word: int) -> can.Message:
        """The frame of a packed ``word`` without COUNTER and CRC (:meth:`_finish` adds them)."""
        counter = self._counters.get(name, 0)
        if plan.protected:
            word |= counter << e2e.COUNTER_START_BIT  # attach_e2e checked the layout
        return self._finish(plan, name, word.to_bytes(plan.message.length, "little"), counter)

    def _finish(self, plan: _Plan, name: str, payload: bytes, counter: int) -> can.Message:
        """The frame of ``payload`` (COUNTER already ``counter``, CRC 0 if protected): the
        profile 2 CRC written and the alive counter advanced for a protected message."""
        if plan.protected:
            if plan.data_id is not None:
                payload = e2e.protect_id(payload, plan.data_id)
            else:
                payload = e2e.protect(payload, plan.message)
            self._counters[name] = (counter + 1) % e2e.COUNTER_MODULO
        return can.Message(arbitration_id=plan.frame_id, is_extended_id=False, data=payload,
                           dlc=len(payload))

    def _encode(self, plan: _Plan, name: str, data: Mapping[str, int | float], *,
                strict: bool) -> can.Message:
        """Encode ``data`` (by field, not modified) into one frame: the one dict cantools
        gets is keyed by DBC signal name, with COUNTER and CRC added."""
        counter = self._counters.get(name, 0)
        signal_of = plan.signal_of
        if not signal_of.keys() >= data.keys():
            unknown = sorted(set(data) - set(signal_of))
            raise EncodeError(f"{name}: unknown signal(s) {', '.join(unknown)}")
        if plan.protected:
            for reserved in (e2e.CRC_SIGNAL, e2e.COUNTER_SIGNAL):
                if reserved in data:
                    raise EncodeError(f"{name}.{reserved} is filled by the Encoder")
            data = {**data, e2e.COUNTER_SIGNAL: counter, e2e.CRC_SIGNAL: 0}
        message = plan.message
        payload = None
        if not strict:  # the per-frame path: no cantools call
            layout = plan.pack
            if plan.pages is not None:
                layout = _page(plan.pages, data.get(plan.selector))  # type: ignore[arg-type]
            if layout is not None:
                payload = _pack(layout, data, message.length)
        if payload is None:
            signals = {signal_of[k]: v for k, v in data.items()}
            try:
                payload = message.encode(signals, scaling=True, padding=False, strict=strict)
            except Exception as exc:  # cantools EncodeError and friends: name the message
                raise EncodeError(f"{name}: {exc}") from exc
        return self._finish(plan, name, payload, counter)

    def decode(self, msg: can.Message, *, choices: bool = False) -> tuple[str, dict[str, object]]:
        """Unchecked decode with this encoder's database (see :func:`decode`)."""
        return decode(msg, self._db, choices=choices)
