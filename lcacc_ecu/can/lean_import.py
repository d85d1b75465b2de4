"""Keep python-can's optional MF4 support out of a process that reads and writes no MF4 file.

``import can`` imports ``can.io.mf4``, which imports asammdf when it is installed (the ``[mf4]``
and ``[dev]`` extras), and asammdf pulls pandas and canmatrix: ~1 s of every node's start-up
on this machine, for a format the ECU never touches (python-can issue #935, open). A process
entry point calls :func:`skip_mf4_support` before anything imports python-can; python-can then
treats asammdf as absent (its own ``ImportError`` path), unless the command line names an
``.mf4`` file, or python-can or asammdf is already imported.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence


def skip_mf4_support(argv: Sequence[str]) -> bool:
    """Hide asammdf from this process unless ``argv`` names an ``.mf4`` file; True if hidden."""
    if "can" in sys.modules or "asammdf" in sys.modules:
        return False
    if any(str(a).lower().endswith(".mf4") for a in argv):
        return False
    sys.modules["asammdf"] = None  # type: ignore[assignment]  # import raises ImportError
    return True
