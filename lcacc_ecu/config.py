"""Parameter files: TOML overrides of the package defaults (the shell's side of params).

The core only validates a mapping (:func:`lcacc_ecu.core.params.params_from_dict`: each field
with its bounds, source and reason); reading a file and decoding TOML happen here, with the
project's one TOML reader (:mod:`lcacc_ecu.tomlfile`), so the algorithm modules never touch
files.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

from lcacc_ecu.core.params import PROFILES, ParamError, Params, params_from_dict
from lcacc_ecu.tomlfile import read_toml

PROFILE_DIR = Path(__file__).resolve().parent / "profiles"


def load_params(path: str | Path, base: Params | None = None) -> Params:
    """Read a TOML override file on top of ``base`` (default: the product profile); errors
    name the file and the field. A file may repeat its base's ``profile`` name but not change
    it: a profile is chosen with --profile, a file overrides values of it."""
    path = Path(path)
    base = base or Params()
    data = read_toml(path, str(path), _file_error)
    named = data.get("profile", base.profile)
    if named != base.profile:
        raise ParamError(f"{path}: profile", f"is {named!r} but the run's profile is "
                         f"{base.profile!r}: choose the profile with --profile {named}")
    try:
        params = params_from_dict(data, base)
        check_bus_ranges(params)
    except ParamError as exc:
        raise ParamError(f"{path}: {exc.field}", exc.problem) from exc
    return params


#: Parameters the ECU puts on the bus as a signal: (section, field, message, signal). Their
#: bounds are the DBC's, not a second set of numbers (a value beyond them would be clipped
#: on the bus while the ECU drives by the unclipped one).
SENT_ON_THE_BUS = (
    ("following", "tau", "ECU_STATUS", "TIME_GAP"),
    ("following", "tau_min_s", "ECU_STATUS", "TIME_GAP"),
    ("following", "tau_max_s", "ECU_STATUS", "TIME_GAP"),
    ("comfort", "a_min", "ECU_CMD", "A_DES"),
    ("comfort", "a_max", "ECU_CMD", "A_DES"),
)


def check_bus_ranges(params: Params) -> None:
    """:class:`ParamError` naming the field when a value the ECU sends cannot travel."""
    from lcacc_ecu.can import limits  # the DBC: loaded by the ECU's commands only

    for section, name, message, signal in SENT_ON_THE_BUS:
        value = float(getattr(getattr(params, section), name))
        if (problem := limits.signal_range(message, signal).problem(value)) is not None:
            raise ParamError(f"{section}.{name}", problem)


def _file_error(file: str, field: str, problem: str) -> ParamError:
    return ParamError(f"{file}: {field}" if field else file, problem)


@cache
def load_profile(name: str) -> Params:
    """A shipped calibration (``lcacc_ecu/profiles/NAME.toml``) over the package defaults."""
    if name not in PROFILES:
        raise ParamError("profile", f"must be one of {list(PROFILES)} (got {name!r})")
    path = PROFILE_DIR / f"{name}.toml"
    data = read_toml(path, str(path), _file_error)
    return params_from_dict(data)
