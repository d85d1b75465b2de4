"""Parameter files: TOML overrides of the package defaults (the shell's side of params).

The core only validates a mapping (:func:`lcacc_ecu.core.params.params_from_dict`); reading a
file and decoding TOML happen here, so the algorithm modules never touch files.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from lcacc_ecu.core.params import ParamError, Params, params_from_dict


def load_params(path: str | Path, base: Params | None = None) -> Params:
    """Read a TOML override file; errors name the file and the field."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ParamError(str(path), f"not valid TOML: {exc}") from exc
    try:
        return params_from_dict(data, base)
    except ParamError as exc:
        raise ParamError(f"{path}: {exc.field}", exc.problem) from exc
