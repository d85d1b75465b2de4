"""Runs that fail cleanly (issue 17): every bad input is one line and exit 2, checked before
anything starts or is deleted; no traceback reaches the user.

One row per input class: (id, argv, environment, files to create, expected exit code, text the
one-line error must contain). ``{tmp}`` in argv and file names is the test's folder.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

DEEP = "a = " + "[" * 500 + "]" * 500 + "\n"
GOOD = 'name = "t"\nduration_s = 1.0\n[host]\nspeed_kmh = 80.0\n'
REFUSED = "ws://127.0.0.1:9/"  # discard port: nothing listens on loopback

# id, argv, env, files {name: bytes}, exit code, message fragment
CASES = [
    ("scenario-not-utf8", ["run", "{tmp}/bad.toml"], {}, {"bad.toml": b"name = \"\xff\xfe\"\n"},
     2, "not UTF-8"),
    ("scenario-nested-500", ["run", "{tmp}/deep.toml"], {}, {"deep.toml": DEEP.encode()},
     2, "nested too deeply"),
    ("params-not-utf8", ["run", "s1", "--params", "{tmp}/p.toml"], {},
     {"p.toml": b"[timing]\n# \xff\n"}, 2, "not UTF-8"),
    ("params-nested-500", ["run", "s1", "--params", "{tmp}/p.toml"], {},
     {"p.toml": DEEP.encode()}, 2, "bad parameter file"),
    ("step-tiny", ["run", "{tmp}/s.toml"], {}, {"s.toml": ("step_s = 1e-300\n" + GOOD).encode()},
     2, "step_s: must be >= 0.001"),
    ("step-half-second", ["run", "{tmp}/s.toml"], {},
     {"s.toml": ('step_s = 0.5\n' + GOOD).encode()}, 2, "step_s: must be <= 0.1"),
    ("speed-1e300", ["run", "{tmp}/s.toml"], {},
     {"s.toml": GOOD.replace("80.0", "1e300").encode()}, 2, "host.speed_kmh: must be <= 250"),
    ("T-vs-step", ["run", "s1", "--params", "{tmp}/p.toml"], {},
     {"p.toml": b"[timing]\nT = 0.1\n"}, 2, "must equal the scenario's step_s"),
    ("mass-1e308", ["run", "s1", "--params", "{tmp}/p.toml"], {},
     {"p.toml": b"[vehicle]\nmass_kg = 1e308\n"}, 2, "vehicle.mass_kg"),
    ("fuzzy-grid", ["run", "s1", "--params", "{tmp}/p.toml"], {},
     {"p.toml": b"[fuzzy]\ngrid_phase = 100000\n"}, 2, "fuzzy.grid_phase"),
    ("run-unknown-interface", ["run", "s1", "-i", "nosuchbus"], {}, {}, 2,
     "unknown CAN interface"),
    ("run-virtual", ["run", "s1", "-i", "virtual", "-c", "x"], {}, {}, 2, "in-process only"),
    ("run-inproc-bus", ["run", "s1", "-i", "lcacc-inproc", "-c", "x"], {}, {}, 2,
     "in-process only"),
    ("run-socketcan-no-device", ["run", "s1", "-i", "socketcan", "-c", "nosuchcan9"], {}, {},
     2, "cannot open the CAN bus"),
    ("run-remote-refused", ["run", "s1", "-i", "remote", "-c", REFUSED], {}, {}, 2,
     "cannot open the CAN bus"),
    ("run-junk-CAN_INTERFACE", ["run", "s1"], {"CAN_INTERFACE": "junk!"}, {}, 2,
     "unknown CAN interface"),
    ("run-junk-CAN_BITRATE", ["run", "s1"], {"CAN_INTERFACE": "socketcan",
     "CAN_CHANNEL": "nosuchcan9", "CAN_BITRATE": "fast"}, {}, 2, "bitrate"),
    ("run-junk-can-config", ["run", "s1", "--can-config", "{tmp}/can.ini"], {},
     {"can.ini": b"\x00\xff garbage [[[\n"}, 2, ""),
    ("run-out-under-a-file", ["run", "s1", "--out", "{tmp}/afile/sub"], {}, {"afile": b"x"},
     2, "--out"),
    ("inject-refused", ["inject", "acc", "on", "-i", "remote", "-c", REFUSED], {}, {}, 2,
     "cannot open the CAN bus"),
    ("monitor-refused", ["monitor", "--duration", "0.1", "-i", "remote", "-c", REFUSED], {}, {},
     2, "cannot open the CAN bus"),
    ("ecu-refused", ["ecu", "-i", "remote", "-c", REFUSED], {}, {}, 2,
     "cannot open the CAN bus"),
    ("ecu-stats-out-missing-folder", ["ecu", "-i", "remote", "-c", REFUSED, "--stats-out",
     "{tmp}/no/such/s.json"], {}, {}, 2, "--stats-out"),
    ("plant-trace-missing-folder", ["plant", "s1", "-i", "remote", "-c", REFUSED, "--trace",
     "{tmp}/no/such/t.csv"], {}, {}, 2, "--trace"),
]


def _env(extra: dict[str, str]) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    return {**env, **extra}


@pytest.mark.parametrize(("argv", "env", "files", "code", "text"),
                         [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_and_its_exit_code(tmp_path, argv, env, files, code, text):
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    old = tmp_path / "old"
    old.mkdir()
    (old / "summary.json").write_text('{"previous": true}')
    args = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    if args[0] == "run" and "--out" not in args:
        args += ["--out", str(old)]
    started = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "hil", *args], capture_output=True, text=True,
                          env=_env(env), timeout=60, check=False)
    took = time.monotonic() - started
    assert "Traceback" not in proc.stderr + proc.stdout, proc.stderr
    assert proc.returncode == code, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    error_lines = [ln for ln in lines if "rror" in ln]
    assert len(error_lines) == 1, proc.stderr
    assert text in proc.stderr, proc.stderr
    assert took < 15, f"failed only after {took:.1f} s"
    # checked before anything was deleted: the previous results are still there
    assert json.loads((old / "summary.json").read_text()) == {"previous": True}
    assert not list(tmp_path.glob(".*partial*"))


def test_a_corrupt_dbc_is_one_line_and_exit_2(monkeypatch, tmp_path):
    from click.testing import CliRunner

    from hil.cli import main
    from lcacc_ecu.can import dbc

    bad = tmp_path / "lcacc.dbc"
    bad.write_text(dbc.DBC_PATH.read_text()[:3000] + "\nBO_ garbage here\n")
    monkeypatch.setattr(dbc, "DBC_PATH", bad)
    dbc.load_database.cache_clear()
    try:
        result = CliRunner().invoke(main, ["inject", "acc", "on", "-i", "virtual", "-c", "x"])
    finally:
        dbc.load_database.cache_clear()
    assert result.exit_code == 2, result.output
    assert "DBC" in result.output and "Traceback" not in result.output
