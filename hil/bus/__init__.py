"""The bus the rig brings: the embedded bus server (a python-can remote bus between the
processes) and the bus logs (BLF, ASC, MF4, candump) a run writes and the tools read."""
