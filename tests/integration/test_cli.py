"""CLI behaviour a user relies on: exit codes and hints for bad input."""

from __future__ import annotations


def test_bad_option_exits_2_with_a_hint(cli):
    proc = cli("run", "s1", "--clock", "sometimes")
    assert proc.returncode == 2
    assert "Invalid value for '--clock'" in proc.stderr and "--help" in proc.stderr


def test_unknown_scenario_exits_2_naming_it(cli):
    proc = cli("run", "no_such_scenario")
    assert proc.returncode == 2
    assert "no_such_scenario" in proc.stderr


def test_bad_scenario_file_names_field_and_problem(cli, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\nduration_s = -3\n')
    proc = cli("run", str(bad))
    assert proc.returncode == 2
    assert "duration_s" in proc.stderr and str(bad) in proc.stderr


def test_inject_rejects_bad_values_with_exit_2(cli):
    proc = cli("inject", "turn-signal", "up")
    assert proc.returncode == 2
    assert "left, right or off" in proc.stderr


def test_scenarios_lists_the_builtins(cli):
    proc = cli("scenarios")
    assert proc.returncode == 0
    names = [line.split()[0] for line in proc.stdout.splitlines()]
    assert {"s1", "s2", "cruise", "unsafe_lane_change", "aborted_lane_change",
            "lead_emergency_brake", "cut_in"} <= set(names)
    # one aligned column of durations, and every line says what its scenario tests (the four
    # fault scenarios all read "Degradation", the label their descriptions start with)
    assert len({line.index(" s  ") for line in proc.stdout.splitlines()}) == 1
    what = {line.split()[0]: line.split(" s  ", 1)[1] for line in proc.stdout.splitlines()}
    assert "Degradation" not in what.values() and len(set(what.values())) == len(what)
    assert what["fault_lo_lost"].startswith("The Lo radar track is dropped for 2 s")
    assert what["fault_host_loss"].endswith("then valid again")  # no cut inside (...)


def test_headline_skips_a_label_and_never_cuts_inside_parentheses() -> None:
    from hil.cli import headline

    assert headline("Paper S1, two leading vehicles (tracking): H cruises. More.") == \
        "Paper S1, two leading vehicles (tracking)"
    assert headline("Degradation: a track (held: 2 s) is lost. Then...") == \
        "A track (held: 2 s) is lost"


def test_bad_parameter_file_exits_2_before_any_process_starts(cli, tmp_path):
    bad = tmp_path / "params.toml"
    bad.write_text("[comfort]\na_min = 1.0\n")
    proc = cli("run", "s1", "--params", str(bad), "--out", str(tmp_path / "out"))
    assert proc.returncode == 2
    assert "comfort.a_min" in proc.stderr and "must be < 0" in proc.stderr
    assert not (tmp_path / "out").exists()


def test_plant_reads_the_runs_parameter_file(cli, tmp_path):
    bad = tmp_path / "params.toml"
    bad.write_text("[modes]\nlane_done_offset_m = -1.0\n")
    proc = cli("plant", "s1", "--params", str(bad))  # checked before the bus is opened
    assert proc.returncode == 2
    assert "modes.lane_done_offset_m" in proc.stderr
