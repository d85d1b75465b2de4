"""`lcacc diag` and `lcacc ecu` refuse bad diagnostic input with exit 2 and a hint."""

from __future__ import annotations

from click.testing import CliRunner

from hil.cli import main


def _run(*args: str):
    return CliRunner().invoke(main, list(args))


def test_bad_did_value_and_mask_exit_2_naming_the_problem() -> None:
    r = _run("diag", "-i", "virtual", "read", "nosuch")
    assert r.exit_code == 2 and "unknown DID 'nosuch'" in r.output and "vin" in r.output
    r = _run("diag", "-i", "virtual", "read", "1234")
    assert r.exit_code == 2 and "DID 1234 is not in the ECU's table" in r.output
    r = _run("diag", "-i", "virtual", "write", "cal_time_gap", "fast")
    assert r.exit_code == 2 and "cal_time_gap is a number in s" in r.output
    # a value the DID cannot carry: refused here, before the bus (it was exit 1, "no response")
    r = _run("diag", "-i", "virtual", "-c", "uds-test-empty", "--timeout", "0.1", "write",
             "cal_time_gap", "1e9")
    assert r.exit_code == 2 and "is outside 0..65.535 s" in r.output
    r = _run("diag", "-i", "virtual", "-c", "uds-test-empty", "--timeout", "0.1", "write",
             "serial", "Ä")
    assert r.exit_code == 2 and "ASCII characters only" in r.output
    r = _run("diag", "-i", "virtual", "read-dtc", "--mask", "0x1FF")
    assert r.exit_code == 2 and "one byte" in r.output


def test_no_ecu_on_the_bus_is_a_timeout_with_a_hint() -> None:
    r = _run("diag", "-i", "virtual", "-c", "uds-test-empty", "--timeout", "0.1", "read", "vin")
    assert r.exit_code == 1 and "is `lcacc ecu` running on this bus?" in r.output


def test_ecu_identity_options_are_checked() -> None:
    r = _run("ecu", "-i", "virtual", "--vin", "TOO-SHORT")
    assert r.exit_code == 2 and "a VIN is 17 characters" in r.output
    r = _run("ecu", "-i", "virtual", "--serial", "x" * 17)
    assert r.exit_code == 2 and "--serial" in r.output
