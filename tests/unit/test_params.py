"""Values that validated and then drove badly are refused where they are given (exit 2 from
the CLI, a ParamError naming the field from a file)."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from hil.cli import main
from hil.sweep.spec import MAX_SAMPLES, SpecError, load_spec
from lcacc_ecu.core.params import ParamError, params_from_dict


@pytest.mark.parametrize(("section", "name", "value"), [
    ("envelope", "takeover_on", 1e9),  # meant no takeover request: a collision
    ("following", "d_safe", 1e12),  # braked to a stop with every check passing
    ("solver", "max_iter", 10**15),  # overflowed the solver's integer: a traceback
])
def test_values_that_drove_badly_are_refused_naming_the_field(section, name, value) -> None:
    with pytest.raises(ParamError) as err:
        params_from_dict({section: {name: value}})
    assert err.value.field == f"{section}.{name}" and "must be <=" in err.value.problem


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
