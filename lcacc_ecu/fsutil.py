"""Files a reader (or a restarted process) must see whole: atomic JSON writes, in the caller's
thread or from a writer thread of their own; and secrets only their owner may read."""

from __future__ import annotations

import contextlib
import json
import os
import threading
from pathlib import Path
from typing import Any


def write_json_atomic(path: Path, data: Any, durable: bool = True,
                      sync_dir: bool = False) -> None:
    """Write ``data`` as JSON to ``path`` so a reader sees the old file or the new one, never
    half of one (temporary file in the same folder, fsync, rename). ``durable=False`` skips the
    fsync: enough for a process that may be killed (the page cache outlives it), not for a
    machine that may crash. ``sync_dir``: also fsync the folder, so the rename itself survives
    a power cut (NVM-like state, written rarely)."""
    write_text_atomic(path, json.dumps(data, indent=1), durable, sync_dir)


def write_private(path: Path, text: str) -> Path:
    """Write ``text`` to a new ``path`` readable by the owner only (0600 from its creation,
    never a moment wider; an older file of that name is replaced)."""
    path.unlink(missing_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    return path


def write_text_atomic(path: Path, text: str, durable: bool = True,
                      sync_dir: bool = False) -> None:
    """:func:`write_json_atomic` of a text already made."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with tmp.open("w") as fh:
            fh.write(text)
            if durable:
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


class BackgroundJson:
    """Writes the latest JSON document handed to :meth:`submit` from a thread of its own, so
    a node's periodic statistics never block its loop on the disk (a write took up to 80 ms
    here on a loaded machine, making a real-time cycle 30 ms late). The document is made in
    the caller's thread (bounded CPU work); the thread only writes, without fsync (the GIL is
    released during the I/O). A document not yet written when a newer one comes is skipped;
    write errors are ignored (a full disk must not stop a node; its final write, after
    :meth:`close`, reports it)."""

    def __init__(self) -> None:
        self._cv = threading.Condition()
        self._pending: tuple[Path, str] | None = None
        self._closed = False
        self._thread: threading.Thread | None = None

    def submit(self, path: Path, data: Any) -> None:
        text = json.dumps(data, indent=1)
        with self._cv:
            if self._closed:
                return
            self._pending = (path, text)
            if self._thread is None:  # started from the loop: it inherits the loop's policy
                self._thread = threading.Thread(target=self._run, name="stats-writer",
                                                daemon=True)
                self._thread.start()
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while self._pending is None and not self._closed:
                    self._cv.wait()
                if self._pending is None:
                    return
                path, text = self._pending
                self._pending = None
            with contextlib.suppress(OSError):
                write_text_atomic(path, text, durable=False)

    def close(self) -> None:
        """Drop what is pending and wait for a write in progress (before the final write)."""
        with self._cv:
            self._closed = True
            self._pending = None
            self._cv.notify()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
