"""The live panel in a real browser: headless Chromium (Debian's) driven by Playwright.

`lcacc run --clock realtime --panel` on the embedded bus; the page must show the values moving,
get every sample (numbered, none missing), and its "turn signal left" button must make the
driver signal: LCACC engages and the lane change completes, as the run's own trace says. The
screenshot is kept as a test artefact (``$LCACC_TEST_ARTEFACTS``, else the test's folder).
"""

from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.serial  # real time

SCENARIO = """
name = "panel_overtake"
description = "H at 90 km/h behind an 80 km/h leader, the left lane empty; a signal when told."
duration_s = 20.0
step_s = 0.05
seed = 5

[road]
lanes = 2

[host]
lane = 0
speed_kmh = 90.0

[driver]
set_speed_kmh = 110.0
time_gap_s = 1.5

[[vehicles]]
name = "lo"
lane = 0
gap_m = 45.0
speed_kmh = 80.0

[[expectations]]
kind = "no_collision"
"""


def _chromium() -> str:
    """Debian's chromium; in CI (.ci/run installs it in the background) wait for it."""
    ready = os.environ.get("LCACC_CHROMIUM_READY")
    if ready:
        end = time.monotonic() + 600
        while not Path(ready).exists() and time.monotonic() < end:
            time.sleep(1)
    path = shutil.which("chromium")
    if path is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is not installed (.ci/run installs Debian's package)")
        pytest.skip("no chromium on this machine: apt-get install chromium")
    return path


def _panel_url(proc: subprocess.Popen[str], timeout_s: float = 60) -> str:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        line = proc.stderr.readline()
        if line.startswith("panel: http://127.0.0.1:"):
            return line.split(" ", 1)[1].strip()
        if not line and proc.poll() is not None:
            break
    raise AssertionError("the run printed no panel URL")


def test_the_panel_shows_the_drive_and_its_turn_signal_button_changes_lane(tmp_path):
    from playwright.sync_api import sync_playwright

    chromium = _chromium()
    scenario = tmp_path / "overtake.toml"
    scenario.write_text(SCENARIO)
    out = tmp_path / "out"
    artefacts = Path(os.environ.get("LCACC_TEST_ARTEFACTS") or tmp_path)
    artefacts.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as pw:
        # the browser first: Chromium's start-up (seconds on a loaded machine) must not eat the
        # real-time run, or the click comes too late for the lane change to finish (seen: a
        # click at 16.5 s of 20 when the browser was started after the run)
        browser = pw.chromium.launch(executable_path=chromium, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1400, "height": 1400})
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        proc = subprocess.Popen([sys.executable, "-m", "hil", "run", str(scenario), "--clock",
                                 "realtime", "--panel", "--quiet", "--out", str(out)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            page.goto(_panel_url(proc))
            page.wait_for_function("window.panelStats && window.panelStats.received > 20",
                                   timeout=20_000)
            before = page.inner_text("#now")
            page.wait_for_function(f"document.getElementById('now').textContent !== {before!r}",
                                   timeout=20_000)  # the values move
            assert page.inner_text("#mode") == "ACC"  # following Lo
            page.click("#turn-left")
            page.wait_for_function("document.getElementById('reply').textContent"
                                   ".includes('turn-signal left')", timeout=20_000)
            page.wait_for_function("document.getElementById('mode').textContent === 'LCACC'",
                                   timeout=10_000)
            page.wait_for_function("document.getElementById('bus').rows.length > 10",
                                   timeout=20_000)  # the bus table
            page.screenshot(path=str(artefacts / "panel.png"), full_page=True)
            proc.wait(60)
            page.wait_for_function("document.getElementById('status').textContent"
                                   ".startsWith('disconnected')", timeout=10_000)
            stats = page.evaluate("window.panelStats")
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
        browser.close()
    assert not errors, errors
    assert proc.returncode == 0, proc.stderr.read()
    rows = list(csv.DictReader((out / "trace.csv").open()))
    # every sample of the run reached the page, in order, none missing
    assert stats["gaps"] == 0 and stats["received"] == stats["lastSeq"] + 1
    assert stats["received"] >= len(rows) - 2
    # the click is in the trace: the driver signalled, LCACC engaged, the change completed
    signal_at = next(float(r["t_s"]) for r in rows if r["turn_signal"] != "0.0")
    assert signal_at > 1.0  # pressed in the page, not by the scenario
    assert any(r["mode"] == "LCACC" for r in rows if float(r["t_s"]) >= signal_at)
    assert rows[-1]["lane_index"] == "1.0" and "done" in {r["lc_phase"] for r in rows}, (
        f"the lane change did not finish: the click reached the run at {signal_at} s "
        f"of {rows[-1]['t_s']}")
    assert (artefacts / "panel.png").stat().st_size > 10_000
