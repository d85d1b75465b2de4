"""The CAN side of the ECU: the DBC contract and everything between frames and core types.

``dbc`` (the DBC and its loader), ``e2e`` (AUTOSAR profile 2 via cantools), ``codec``
(encode/decode, scaling), ``supervision`` (receive checks, validity), ``contract`` (frames <->
``core.types``), ``bus`` (python-can bus from options and config), ``busload``, ``table``
(README table), ``bench`` (receive throughput). See docs/can.md.
"""
