"""Parameter files: TOML overrides of the package defaults (the shell's side of params).

The core only validates a mapping (:func:`lcacc_ecu.core.params.params_from_dict`); reading a
file and decoding TOML happen here, so the algorithm modules never touch files.
"""

from __future__ import annotations

import tomllib
from functools import cache
from pathlib import Path

from lcacc_ecu.core.params import PROFILES, ParamError, Params, params_from_dict

PROFILE_DIR = Path(__file__).resolve().parent / "profiles"


def load_params(path: str | Path, base: Params | None = None) -> Params:
    """Read a TOML override file on top of ``base`` (default: the product profile); errors
    name the file and the field. A file may repeat its base's ``profile`` name but not change
    it: a profile is chosen with --profile, a file overrides values of it."""
    path = Path(path)
    base = base or Params()
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ParamError(str(path), f"not valid TOML: {exc}") from exc
    named = data.get("profile", base.profile)
    if named != base.profile:
        raise ParamError(f"{path}: profile", f"is {named!r} but the run's profile is "
                         f"{base.profile!r}: choose the profile with --profile {named}")
    try:
        return params_from_dict(data, base)
    except ParamError as exc:
        raise ParamError(f"{path}: {exc.field}", exc.problem) from exc


@cache
def load_profile(name: str) -> Params:
    """A shipped calibration (``lcacc_ecu/profiles/NAME.toml``) over the package defaults."""
    if name not in PROFILES:
        raise ParamError("profile", f"must be one of {list(PROFILES)} (got {name!r})")
    data = tomllib.loads((PROFILE_DIR / f"{name}.toml").read_text(encoding="utf-8"))
    return params_from_dict(data)
