"""Byte-compile the project's sources, as pip does when it installs a package.

A benchmark that spawns interpreters must measure the program, not the checkout: a node imports
54-57 of the project's modules, and where their cached bytecode is missing or stale while
PYTHONDONTWRITEBYTECODE is set, Python compiles every one of them again at every start: 65-110 ms
of CPU a node on the README's machines. An installed copy never pays that, since pip
byte-compiles at install; an editable checkout does until something writes the ``__pycache__``
files. The benchmarks that spawn interpreters call :func:`compile_sources` first.
"""

from __future__ import annotations

import compileall
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("lcacc_ecu", "hil")


def compile_sources(root: Path = ROOT) -> None:
    """Write the packages' missing or stale ``.pyc`` files; up-to-date ones are left alone."""
    for package in PACKAGES:
        if not compileall.compile_dir(root / package, quiet=1):
            raise RuntimeError(f"byte-compiling {root / package} failed (see the errors above)")


if __name__ == "__main__":
    compile_sources()
