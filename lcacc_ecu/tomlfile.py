"""The one reader of the project's TOML files: decoding and typed, bounded table checks.

Scenario files (hil.scenario.schema), sweep specs (hil.sweep.spec) and parameter files
(lcacc_ecu.config; the [vehicle] section ``lcacc calibrate`` writes is one of them) are read
with :func:`read_toml` and checked with :class:`Table`, so a bad file is reported the same way
whatever it is: the file, the field as a dotted path (``vehicles[2].events[0].at_s``) and the
problem, and a key nobody reads is an error, never a silently ignored typo. Each reader
raises its own exception type (``error(file, field, problem)``).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from lcacc_ecu.can.limits import SignalRange

#: Makes a reader's exception from (file, dotted field, problem).
ErrorFactory = Callable[[str, str, str], Exception]
#: ``default`` of a getter for a key that must be there.
REQUIRED: Any = object()


def read_toml(source: Path | str, file: str, error: ErrorFactory) -> dict[str, Any]:
    """Decode a TOML file (a path) or text (a str) named ``file`` in messages; every way it
    can be unreadable is ``error(file, "", problem)``."""
    try:
        text = source.read_text(encoding="utf-8") if isinstance(source, Path) else source
        return tomllib.loads(text)
    except UnicodeDecodeError as exc:
        raise error(file, "", f"not UTF-8 text (byte {exc.start}: {exc.reason}); save the file "
                    "as UTF-8") from None
    except OSError as exc:
        raise error(file, "", f"cannot read it: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(file, "", f"not valid TOML: {exc}") from None
    except RecursionError:
        raise error(file, "", "not valid TOML: nested too deeply to parse") from None


class Table:
    """One TOML table being read: typed getters with bounds, leftover keys are errors.

    ``error(file, field, problem)`` makes the reader's own exception (ScenarioError,
    SpecError, ...): every file type names the file, the dotted field and the problem the
    same way, from one set of checks."""

    def __init__(self, data: Mapping[str, Any], path: str, file: str,
                 error: ErrorFactory) -> None:
        self.data, self.path, self.file, self._error = data, path, file, error
        self._used: set[str] = set()

    def at(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def error(self, key: str, problem: str) -> Exception:
        return self._error(self.file, self.at(key) if key else self.path, problem)

    def has(self, key: str) -> bool:
        return key in self.data

    def _raw(self, key: str, default: Any) -> Any:
        self._used.add(key)
        if key not in self.data:
            if default is REQUIRED:
                raise self.error(key, "is required")
            return default
        return self.data[key]

    def value(self, key: str, default: Any = REQUIRED) -> Any:
        """The raw value (any TOML type), for checks of the reader's own."""
        return self._raw(key, default)

    def num(self, key: str, default: Any = REQUIRED, *, gt: float | None = None,
            ge: float | None = None, lt: float | None = None, le: float | None = None) -> Any:
        v = self._raw(key, default)
        if key not in self.data:
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.error(key, f"must be a number (got {v!r})")
        v = float(v)
        if not math.isfinite(v):
            raise self.error(key, f"must be finite (got {v!r})")
        checks = ((gt, ">", lambda b: v > b), (ge, ">=", lambda b: v >= b),
                  (lt, "<", lambda b: v < b), (le, "<=", lambda b: v <= b))
        for bound, word, ok in checks:
            if bound is not None and not ok(bound):
                raise self.error(key, f"must be {word} {bound:g} (got {v:g})")
        return v

    def on_bus(self, key: str, default: Any, signal: SignalRange, scale: float = 1.0,
               unit: str | None = None) -> Any:
        """A number that is sent as ``signal``: within the DBC's range of it (the file gives
        ``scale`` x the signal's value, e.g. km/h for m/s), never clipped on the bus."""
        v = self.num(key, default)
        if key in self.data and (problem := signal.problem(v, scale, unit)) is not None:
            raise self.error(key, problem)
        return v

    def int_(self, key: str, default: Any = REQUIRED, *, ge: int | None = None,
             lt: int | None = None) -> Any:
        v = self._raw(key, default)
        if key not in self.data:
            return v
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(key, f"must be an integer (got {v!r})")
        if ge is not None and v < ge:
            raise self.error(key, f"must be >= {ge} (got {v})")
        if lt is not None and v >= lt:
            raise self.error(key, f"must be < {lt} (got {v})")
        return v

    def bool_(self, key: str, default: Any = REQUIRED) -> Any:
        v = self._raw(key, default)
        if key in self.data and not isinstance(v, bool):
            raise self.error(key, f"must be true or false (got {v!r})")
        return v

    def str_(self, key: str, default: Any = REQUIRED,
             choices: tuple[str, ...] | None = None) -> Any:
        v = self._raw(key, default)
        if key not in self.data:
            return v
        if not isinstance(v, str):
            raise self.error(key, f"must be a string (got {v!r})")
        if choices is not None and v not in choices:
            raise self.error(key, f"must be one of {', '.join(choices)} (got {v!r})")
        return v

    def table(self, key: str, required: bool = False) -> Table:
        v = self._raw(key, REQUIRED if required else {})
        if not isinstance(v, Mapping):
            raise self.error(key, "must be a table")
        return Table(v, self.at(key), self.file, self._error)

    def tables(self, key: str) -> list[Table]:
        v = self._raw(key, [])
        if not isinstance(v, list):
            raise self.error(key, "must be an array of tables ([[...]])")
        out = []
        for i, item in enumerate(v):
            if not isinstance(item, Mapping):
                raise self._error(self.file, f"{self.at(key)}[{i}]", "must be a table")
            out.append(Table(item, f"{self.at(key)}[{i}]", self.file, self._error))
        return out

    def done(self) -> None:
        """Reject keys nobody read (typos, unsupported options)."""
        for key in self.data:
            if key not in self._used:
                known = ", ".join(sorted(self._used))
                raise self.error(key, f"unknown key (known here: {known})")
