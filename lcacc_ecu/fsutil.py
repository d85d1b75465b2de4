"""Files a reader (or a restarted process) must see whole: atomic JSON writes."""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path
from typing import Any


def write_json_atomic(path: Path, data: Any, sync_dir: bool = False) -> None:
    """Write ``data`` as JSON to ``path`` so a reader sees the old file or the new one, never
    half of one (temporary file in the same folder, fsync, rename). ``sync_dir``: also fsync
    the folder, so the rename itself survives a power cut (NVM-like state, written rarely)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with tmp.open("w") as fh:
            fh.write(json.dumps(data, indent=1))
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    if not sync_dir:
        return
    with contextlib.suppress(OSError):
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
