"""The embedded bus's secret stays the owner's: not in the nodes' logs, not in argv.

The URL's path is the capability to join a run (docs/security.md). It is kept in bus.url
(0600) and handed to the nodes in their environment; the logs that other users could read
carried it until now, and the documented way to join a run put it in argv.
"""

from __future__ import annotations

import shutil
import stat
import subprocess
from pathlib import Path

import pytest
from click.testing import CliRunner

from hil.bus.server import EmbeddedBus
from hil.cli import main


def _token(url: str) -> str:
    return url.strip().rsplit("/", 1)[1]


def test_a_run_keeps_its_url_out_of_the_logs_and_the_logs_to_the_owner(run_scenario) -> None:
    proc, _, out = run_scenario("s1")
    token = _token((out / "bus.url").read_text())
    assert len(token) >= 22
    assert token not in proc.stderr and token not in proc.stdout
    for name in ("ecu.log", "plant.log", "summary.json", "ecu_stats.json", "plant.json"):
        assert token not in (out / name).read_text(errors="replace"), name
    assert "<secret>" in (out / "ecu.log").read_text()  # the banner names the bus, redacted
    for name in ("ecu.log", "plant.log", "bus.url"):
        mode = stat.S_IMODE((out / name).stat().st_mode)
        assert mode & 0o077 == 0, f"{name} is {oct(mode)}"


@pytest.mark.skipif(shutil.which("setpriv") is None, reason="util-linux setpriv not installed")
def test_another_user_cannot_read_the_url_or_the_logs(run_scenario) -> None:
    import os

    if os.geteuid() != 0:
        pytest.skip("needs root to act as user nobody")
    _, _, out = run_scenario("s1")
    for name in ("bus.url", "ecu.log", "plant.log"):
        res = subprocess.run(["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups",
                              "cat", str(out / name)], capture_output=True, text=True,
                             check=False)
        assert res.returncode != 0 and "ermission denied" in res.stderr, name


def test_channel_file_joins_a_bus_without_the_url_in_argv(tmp_path: Path) -> None:
    with EmbeddedBus() as eb:
        url_file = eb.write_url(tmp_path)
        listener = eb.local_bus()
        try:
            res = CliRunner().invoke(main, ["send", "-i", "remote", "--channel-file",
                                            str(url_file), "130#0102"])
            assert res.exit_code == 0, res.output
            got = listener.recv(2.0)
            assert got is not None and got.arbitration_id == 0x130
            assert bytes(got.data) == b"\x01\x02"
        finally:
            listener.shutdown()


@pytest.mark.parametrize("case", ["both", "empty", "missing"])
def test_a_bad_channel_file_is_a_usage_error(tmp_path: Path, case: str) -> None:
    f = tmp_path / "bus.url"
    if case != "missing":
        f.write_text("" if case == "empty" else "ws://127.0.0.1:1/x\n")
    args = ["send", "-i", "remote", "--channel-file", str(f), "130#01"]
    if case == "both":
        args[3:3] = ["-c", "ws://127.0.0.1:1/y"]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 2, res.output
    assert {"both": "not both", "empty": "is empty", "missing": "No such file"}[case] in res.output


def test_redact_hides_every_websocket_path() -> None:
    from lcacc_ecu.can.bus import redact

    text = "on ws://127.0.0.1:4242/AbC-d_e, and wss://[::1]:1/q?x=1; vcan0 stays"
    assert redact(text) == ("on ws://127.0.0.1:4242/<secret>, and wss://[::1]:1/<secret>; "
                            "vcan0 stays")
