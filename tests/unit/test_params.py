"""Values that validated and then drove badly are refused where they are given (exit 2 from
the CLI, a ParamError naming the field from a file)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from click.testing import CliRunner

from hil.cli import main
from hil.sweep.spec import MAX_SAMPLES, SpecError, load_spec
from lcacc_ecu.core.params import ParamError, Params, params_from_dict


@pytest.mark.parametrize(("section", "name", "value"), [
    ("envelope", "takeover_on", 1e9),  # meant no takeover request: a collision
    ("following", "d_safe", 1e12),  # braked to a stop with every check passing
    ("solver", "max_iter", 10**15),  # overflowed the solver's integer: a traceback
])
def test_values_that_drove_badly_are_refused_naming_the_field(section, name, value) -> None:
    with pytest.raises(ParamError) as err:
        params_from_dict({section: {name: value}})
    assert err.value.field == f"{section}.{name}" and "must be <=" in err.value.problem


def _numeric_fields():
    """(section.name, value, rules) of every numeric parameter."""
    for section in dataclasses.fields(Params):
        value = getattr(Params(), section.name)
        if not dataclasses.is_dataclass(value):
            continue
        for f in dataclasses.fields(value):
            v = getattr(value, f.name)
            first = v[0] if isinstance(v, tuple) and v else v
            if isinstance(first, (int, float)) and not isinstance(first, bool):
                yield f"{section.name}.{f.name}", v, f.metadata["rules"]


def test_every_numeric_parameter_has_an_upper_bound():
    """A limit nobody meant (1e9, 1e12) is refused where it is given, for every parameter."""
    unbounded = [name for name, _, rules in _numeric_fields()
                 if rules.get("le") is None and rules.get("lt") is None
                 and rules.get("choices") is None]
    assert not unbounded, unbounded


@pytest.mark.parametrize(("name", "value", "rules"), list(_numeric_fields()),
                         ids=lambda x: x if isinstance(x, str) else "")
def test_ten_times_the_upper_bound_is_refused_naming_the_field(name, value, rules):
    bound = rules.get("le") if rules.get("le") is not None else rules.get("lt")
    if bound is None:
        pytest.skip("a choice")
    section, field = name.split(".")
    bad = 10 * bound + 1
    bad = [bad] * len(value) if isinstance(value, tuple) else (
        int(bad) if isinstance(value, int) else bad)
    with pytest.raises(ParamError) as err:
        params_from_dict({section: {field: bad}})
    assert err.value.field == name


@pytest.mark.parametrize("args", [
    ["run", "s1", "--lockstep-timeout", "nan"],
    ["run", "s1", "--lockstep-timeout", "inf"],
    ["replay", "x.blf", "--tolerance", "nan"],
    ["inject", "-i", "virtual", "fault", "drop", "OBJ_LO", "--duration", "nan"],
    ["diag", "-i", "virtual", "--timeout", "nan", "read", "vin"],
])
def test_a_non_finite_number_is_a_usage_error(args) -> None:
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 2, res.output
    assert "not a finite number" in res.output or "not in the range" in res.output


def test_a_sweep_draws_a_bounded_number_of_samples(tmp_path: Path) -> None:
    spec = tmp_path / "big.toml"
    spec.write_text(f'base = "s1"\nsamples = {MAX_SAMPLES + 1}\n[[axes]]\n'
                    'path = "driver.time_gap_s"\nrange = [1.0, 2.0]\n')
    with pytest.raises(SpecError, match="at most"):
        load_spec(spec)


@pytest.mark.parametrize(("text", "field", "signal"), [
    ("[following]\ntau_max_s = 4.0\n", "following.tau_max_s", "ECU_STATUS.ECU_STATUS_TIME_GAP"),
    ("[following]\ntau_min_s = 0.3\ntau = 0.4\n", "following.tau", "ECU_STATUS_TIME_GAP"),
    ("[comfort]\na_min = -16.0\n", "comfort.a_min", "ECU_CMD.A_DES"),
])
def test_a_value_the_ecu_sends_must_fit_its_signal(tmp_path: Path, text: str, field: str,
                                                   signal: str) -> None:
    """Issue 27: Params allowed a time gap up to 5 s while ECU_STATUS_TIME_GAP carries
    0.5..3.6 s, so a 4 s tau_max_s drove by 4 s and reported 3.6 s. The DBC's range is the
    bound, checked where the file is read."""
    from lcacc_ecu.config import load_params

    path = tmp_path / "p.toml"
    path.write_text(text)
    with pytest.raises(ParamError, match=rf"{path}: {field}: must be within .*{signal}"):
        load_params(path)


def test_the_shipped_profiles_fit_the_bus() -> None:
    from lcacc_ecu.config import SENT_ON_THE_BUS, check_bus_ranges, load_profile

    assert len(SENT_ON_THE_BUS) >= 5
    for name in ("paper", "product"):
        check_bus_ranges(load_profile(name))
