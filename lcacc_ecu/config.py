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
        return params_from_dict(data, base)
    except ParamError as exc:
        raise ParamError(f"{path}: {exc.field}", exc.problem) from exc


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
