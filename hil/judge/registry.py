"""The one registry of expectation kinds: name, typed parameters, check, docs row.

Every kind is declared once with :func:`register`: its parameter fields (type, default, bounds,
unit, one-line doc), the check function and the sentence saying when it passes. The scenario
loader validates ``[[expectations]]`` tables through :func:`parse_expectation`, the judge runs
the checks (:func:`hil.judge.expectations.evaluate`) and ``tools/expectation_table.py``
renders the docs table of ``docs/scenarios.md`` from :func:`render_table`.

Kinds marked ``default`` judge every run: a scenario that lists none still gets them with
their default limits; it may tighten a limit (``tighten = "le"``: only a smaller value is
accepted) or opt out with ``enabled = false`` and a written ``reason``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from lcacc_ecu.can.table import replace_between

REQUIRED: Any = type("Required", (), {"__repr__": lambda self: "required"})()
#: Keys every expectation table may have besides its kind's own parameters.
COMMON_KEYS = ("kind", "name", "from_s", "to_s", "during", "enabled", "reason")
DURING = ("manoeuvre",)


class ParamProblem(ValueError):
    """An expectation table is invalid; ``field`` is the key (``modes[2]``), relative to it."""

    def __init__(self, field_name: str, problem: str) -> None:
        super().__init__(f"{field_name}: {problem}")
        self.field = field_name
        self.problem = problem


@dataclass(frozen=True)
class Field:
    """One parameter of a kind.

    ``type``: "number", "integer", "string", "bool" or "strings" (a non-empty list of strings).
    ``tighten = "le"``: the default is a limit a scenario may only lower (default kinds).
    """

    name: str
    type: str
    doc: str
    default: Any = REQUIRED
    unit: str = ""
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple[str, ...] | None = None
    tighten: str | None = None

    def describe(self) -> str:
        """``name`` (unit, bounds, default) for the docs table."""
        bits = [self.unit] if self.unit else []
        for word, bound in ((">", self.gt), (">=", self.ge), ("<", self.lt), ("<=", self.le)):
            if bound is not None:
                bits.append(f"{word} {bound:g}")
        if self.choices:
            bits.append("/".join(self.choices))
        if self.tighten == "le":
            bits.append("may only be lowered")
        if self.default is REQUIRED:
            bits.append("required")
        elif self.default is not None:
            d = self.default
            bits.append(f"default {d:g}" if isinstance(d, float) else f"default {d}")
        else:
            bits.append("optional")
        return f"`{self.name}` ({', '.join(bits)}): {self.doc}"


@dataclass(frozen=True)
class Context:
    """What the loader knows when it validates: the run length and the ``[[faults]]``."""

    duration_s: float = math.inf
    faults: Sequence[Any] = ()  # hil.scenario.faults.FaultSpec (message, kind, at_s, ...)


@dataclass(frozen=True)
class Reading:
    """How a check line reads: what its value is, the unit, the side of the limit that passes
    (``<=`` or ``>=``) and what it means that there is no value (``absent``: why a check that
    found nothing to measure judged nothing, or why a failed one has no figure).

    The verdict lines and report.html print ``what value unit (sense limit unit)`` from it, so
    nobody needs the docs to tell a worst excess from a margin."""

    what: str
    unit: str = ""
    sense: str = "<="
    absent: str = "nothing to measure in the window"

    def result(self, name: str, passed: bool, value: float | None, limit: float | None,
               judged: bool = True, at_s: float | None = None) -> CheckResult:
        """The check line ``name`` as this reading words it (``why`` when there is no value
        or nothing was judged)."""
        why = self.absent if value is None or not judged else ""
        return CheckResult(name, passed, value, limit, judged, self.what, self.unit,
                           self.sense, why, at_s)


@dataclass(frozen=True)
class Kind:
    """An expectation kind. ``check(rows, params, judge_context)`` returns ``(passed, value,
    limit)`` - optionally then ``judged`` and the time a failure was decided - or a
    :class:`Report`; ``resolve(params, context)`` adds derived parameters
    (e.g. a fault's start) or raises :class:`ParamProblem` for cross-field rules."""

    name: str
    passes: str  # the docs' "passes when" sentence
    fields: tuple[Field, ...]
    check: Callable[..., Any]
    default: bool = False
    qualifier: str | None = None  # the parameter whose value extends the default name
    resolve: Callable[[dict[str, Any], Context], dict[str, Any]] | None = None
    aliases: tuple[str, ...] = ()
    reading: Reading | Callable[[Mapping[str, Any], float | None], Reading] = Reading("value")

    def reading_for(self, params: Mapping[str, Any], value: float | None) -> Reading:
        """The reading of a single-result kind (a function of the parameters for kinds whose
        passing side depends on them)."""
        return self.reading(params, value) if callable(self.reading) else self.reading

    def field(self, name: str) -> Field:
        return next(f for f in self.fields if f.name == name)

    def defaults(self) -> dict[str, Any]:
        """Parameters with every field at its default (kinds without required fields)."""
        return {f.name: f.default for f in self.fields}


@dataclass(frozen=True)
class Expectation:
    """One pass/fail check of the run; ``params`` as validated for its ``kind``."""

    kind: str
    name: str
    params: Mapping[str, Any] = field(default_factory=dict)
    from_s: float | None = None
    to_s: float | None = None
    during: str | None = None  # "manoeuvre": only rows of a lane change in progress


@dataclass(frozen=True)
class OptOut:
    """A default kind a scenario switched off, and the reason written in the file."""

    kind: str
    reason: str


@dataclass
class CheckResult:
    """Outcome of one expectation (or one part of a multi-part kind: ``name.part``).

    ``judged`` False: the check found nothing to measure (the role never existed, no steady
    window). It does not fail the run, and it is reported as "not judged", never as a pass.
    """

    name: str
    passed: bool
    value: float | None
    limit: float | None
    judged: bool = True
    what: str = "value"
    unit: str = ""
    sense: str = "<="
    why: str = ""  # why it was not judged, or why a failed check has no value
    at_s: float | None = None  # when it first went wrong (simulated time), where a check knows


@dataclass
class Part:
    """One figure of a multi-part kind (judged unless it passed without a value)."""

    part: str
    passed: bool
    value: float | None
    limit: float | None
    reading: Reading = Reading("value")
    at_s: float | None = None  # the row that decided a failure (simulated time)


def was_judged(passed: bool, value: float | None) -> bool:
    """A check that passed without a measured value judged nothing."""
    return not (passed and value is None)


@dataclass
class Report:
    """What a multi-part kind returns: its parts (each a check line) and its summary block."""

    parts: list[Part]
    detail: dict[str, Any]


KINDS: dict[str, Kind] = {}
ALIASES: dict[str, str] = {}


def register(kind: Kind) -> Kind:
    """Add a kind; its name and aliases must be new."""
    for name in (kind.name, *kind.aliases):
        if name in KINDS or name in ALIASES:
            raise ValueError(f"expectation kind {name!r} registered twice")
    KINDS[kind.name] = kind
    for alias in kind.aliases:
        ALIASES[alias] = kind.name
    return kind


def kind_names() -> tuple[str, ...]:
    """Every accepted ``kind`` value: names and (deprecated) aliases."""
    return (*KINDS, *ALIASES)


def default_kinds() -> tuple[Kind, ...]:
    return tuple(k for k in KINDS.values() if k.default)


def lookup(name: str) -> Kind:
    return KINDS[ALIASES.get(name, name)]


# ---------------------------------------------------------------------------- validation
def _number(key: str, v: Any, f: Field) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ParamProblem(key, f"must be a number (got {v!r})")
    v = float(v)
    if not math.isfinite(v):
        raise ParamProblem(key, f"must be finite (got {v!r})")
    for bound, word, ok in ((f.gt, ">", v > (f.gt or 0)), (f.ge, ">=", v >= (f.ge or 0)),
                            (f.lt, "<", v < (f.lt or 0)), (f.le, "<=", v <= (f.le or 0))):
        if bound is not None and not ok:
            raise ParamProblem(key, f"must be {word} {bound:g} (got {v:g})")
    if f.tighten == "le" and v > f.default:
        raise ParamProblem(key, f"may only tighten the default limit {f.default:g} "
                           f"(got {v:g}); a scenario never loosens a default check")
    return v


def _value(f: Field, v: Any) -> Any:
    key = f.name
    if f.type == "number":
        return _number(key, v, f)
    if f.type == "integer":
        if isinstance(v, bool) or not isinstance(v, int):
            raise ParamProblem(key, f"must be an integer (got {v!r})")
        _number(key, v, f)
        return v
    if f.type == "bool":
        if not isinstance(v, bool):
            raise ParamProblem(key, f"must be true or false (got {v!r})")
        return v
    if f.type == "string":
        if not isinstance(v, str):
            raise ParamProblem(key, f"must be a string (got {v!r})")
        if f.choices is not None and v not in f.choices:
            raise ParamProblem(key, f"must be one of {', '.join(f.choices)} (got {v!r})")
        return v
    if f.type == "strings":
        if not isinstance(v, list) or not v:
            raise ParamProblem(key, "must be a non-empty list of strings")
        for i, s in enumerate(v):
            if not isinstance(s, str) or (f.choices is not None and s not in f.choices):
                raise ParamProblem(f"{key}[{i}]", f"must be one of "
                                   f"{', '.join(f.choices or ())} (got {s!r})")
        return tuple(v)
    raise AssertionError(f"unknown field type {f.type!r}")


def validate(kind: Kind, data: Mapping[str, Any], ctx: Context) -> dict[str, Any]:
    """The kind's parameters from a table (common keys ignored); unknown keys are errors."""
    own = {f.name for f in kind.fields}
    for key in data:
        if key not in own and key not in COMMON_KEYS:
            known = ", ".join(sorted(own | set(COMMON_KEYS)))
            raise ParamProblem(key, f"unknown key (known here: {known})")
    params: dict[str, Any] = {}
    for f in kind.fields:
        if f.name not in data:
            if f.default is REQUIRED:
                raise ParamProblem(f.name, "is required")
            params[f.name] = f.default
        else:
            params[f.name] = _value(f, data[f.name])
    return kind.resolve(params, ctx) if kind.resolve else params


def _optional_time(data: Mapping[str, Any], key: str, ctx: Context) -> float | None:
    if key not in data:
        return None
    return _number(key, data[key], Field(key, "number", "", None, ge=0.0, le=ctx.duration_s))


def parse_expectation(data: Mapping[str, Any], ctx: Context) -> Expectation | OptOut:
    """One ``[[expectations]]`` table -> an :class:`Expectation`, or an :class:`OptOut` of a
    default kind (``enabled = false`` with a non-empty ``reason``)."""
    name = data.get("kind", REQUIRED)
    if name is REQUIRED:
        raise ParamProblem("kind", "is required")
    if not isinstance(name, str) or name not in kind_names():
        raise ParamProblem("kind", f"must be one of {', '.join(kind_names())} (got {name!r})")
    kind = lookup(name)
    enabled = data.get("enabled", True)
    if not isinstance(enabled, bool):
        raise ParamProblem("enabled", f"must be true or false (got {enabled!r})")
    reason = data.get("reason")
    if reason is not None and (not isinstance(reason, str) or not reason.strip()):
        raise ParamProblem("reason", "must be a non-empty string")
    if not enabled:
        if not kind.default:
            raise ParamProblem("enabled", f"only a default kind can be switched off "
                               f"({', '.join(k.name for k in default_kinds())}); "
                               f"delete the expectation instead")
        if reason is None:
            raise ParamProblem("reason", f"is required to opt out of the default "
                               f"{kind.name!r} check: say why in the file")
        extra = set(data) - {"kind", "enabled", "reason"}
        if extra:
            raise ParamProblem(sorted(extra)[0], "an opted-out expectation takes only kind, "
                               "enabled and reason")
        return OptOut(kind.name, reason.strip())
    if reason is not None:
        raise ParamProblem("reason", "is only for enabled = false (opting out)")
    params = validate(kind, data, ctx)
    from_s, to_s = _optional_time(data, "from_s", ctx), _optional_time(data, "to_s", ctx)
    if from_s is not None and to_s is not None and to_s <= from_s:
        raise ParamProblem("to_s", f"must be > from_s ({from_s:g})")
    during = data.get("during")
    if during is not None and during not in DURING:
        raise ParamProblem("during", f"must be one of {', '.join(DURING)} (got {during!r})")
    qualifier = params.get(kind.qualifier) if kind.qualifier else None
    default_name = f"{kind.name}_{qualifier}" if qualifier else kind.name
    label = data.get("name", default_name)
    if not isinstance(label, str) or not label:
        raise ParamProblem("name", f"must be a non-empty string (got {label!r})")
    return Expectation(kind.name, label, params, from_s, to_s, during)


def with_defaults(listed: Sequence[Expectation], opt_outs: Sequence[OptOut],
                  ctx: Context | None = None) -> tuple[Expectation, ...]:
    """The listed expectations plus every default kind neither listed nor opted out (with
    its ``resolve`` applied, so it sees the scenario's ``ctx`` as a listed one does)."""
    have = {e.kind for e in listed} | {o.kind for o in opt_outs}
    ctx = ctx or Context()
    extra = [Expectation(k.name, k.name, k.resolve(k.defaults(), ctx) if k.resolve
                         else k.defaults())
             for k in default_kinds() if k.name not in have]
    return (*listed, *extra)


# ---------------------------------------------------------------------------- docs
BEGIN = "<!-- BEGIN expectation kinds (generated by tools/expectation_table.py) -->"
END = "<!-- END expectation kinds -->"


def render_table() -> str:
    """The markdown table of every kind, from the registry."""
    lines = ["| kind | parameters | passes when |", "| --- | --- | --- |"]
    for k in KINDS.values():
        name = f"`{k.name}`" + (" (default)" if k.default else "")
        if k.aliases:
            name += "; old name " + ", ".join(f"`{a}`" for a in k.aliases)
        params = "<br>".join(f.describe() for f in k.fields) or "-"
        lines.append(f"| {name} | {params} | {k.passes} |")
    return "\n".join(lines)


def replace_region(text: str, table: str) -> str:
    """``text`` with the generated region replaced by ``table``."""
    return replace_between(text, BEGIN, END, table)


def region_up_to_date(text: str) -> bool:
    return replace_region(text, render_table()) == text
