"""Diagnostics like a production ECU: UDS (ISO 14229) on ISO-TP, with a persistent DTC memory.

``dtc`` (status bits, debounce) and ``monitor`` (which DTCs, their test rules) are pure;
``server`` is the UDS application layer (udsoncan requests/responses), ``service`` serves it
on can-isotp inside the node bus's ``recv`` (between cycles) and has the writer thread,
``link`` is what they share with the node loop, ``store`` the state files, ``dids`` the data
identifiers (server and client), ``security`` the SecurityAccess seed/key.
:func:`lcacc_ecu.diag.ecu.setup` wires them for `lcacc ecu`.
"""
