"""Progress on stderr: plain lines every few seconds into a log, a redrawn bar on a terminal."""

from __future__ import annotations

import io

from hil.progress import Progress


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_log_gets_one_whole_line_every_interval():
    out, clock = io.StringIO(), FakeClock()
    bar = Progress("s1 [lcacc]", 35.0, "s", stream=out, every_s=5.0, now=clock)
    for k in range(1, 24):  # 0.5 s of wall time per update, 11.5 s in all
        clock.t += 0.5
        bar.update(k * 1.5, "simulated")
    bar.close()
    lines = out.getvalue().splitlines()
    assert lines == ["s1 [lcacc]: 15.0 / 35.0 s simulated (43 %), 5 s elapsed",
                     "s1 [lcacc]: 30.0 / 35.0 s simulated (86 %), 10 s elapsed"]


def test_a_terminal_gets_a_bar_redrawn_in_place_and_a_newline_at_the_end():
    out, clock = Tty(), FakeClock()
    bar = Progress("battery", 4, stream=out, now=clock)
    clock.t += 1.0
    bar.update(1, "runs, 0 failed")
    clock.t += 1.0
    bar.update(4, "runs, 1 failed")
    bar.close()
    text = out.getvalue()
    assert text.count("\r") == 2 and text.endswith("\n") and text.count("\n") == 1
    assert "[######..................] battery: 1 / 4 runs, 0 failed (25 %)" in text
    assert "[########################] battery: 4 / 4 runs, 1 failed (100 %)" in text


def test_quiet_writes_nothing():
    out = Tty()
    bar = Progress("s1", 35.0, "s", enabled=False, stream=out)
    bar.update(35.0, force=True)
    bar.close()
    assert out.getvalue() == ""
