"""Sweep specs: variants from grid and random axes; every bad spec names its file and field."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
from click.testing import CliRunner

from hil.cli import main
from hil.sweep.spec import SpecError, load_spec, set_path

DATA = Path(__file__).resolve().parent.parent / "data" / "sweep"


def _spec(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "spec.toml"
    path.write_text(text)
    return path


def test_grid_axes_form_a_product_and_vehicles_are_addressed_by_name(tmp_path: Path) -> None:
    spec = load_spec(_spec(tmp_path, 'base = "s1"\ncontrollers = ["lcacc", "acc"]\n'
                           '[[axes]]\npath = "vehicles.rd.speed_kmh"\nvalues = [60, 75, 90]\n'
                           '[[axes]]\npath = "vehicles.rd.gap_m"\nvalues = [-20.0, -40.0]\n'))
    variants = spec.variants()
    assert len(variants) == 6 and len({v.id for v in variants}) == 6
    assert {(v.values["vehicles.rd.speed_kmh"], v.values["vehicles.rd.gap_m"])
            for v in variants} == {(s, g) for s in (60, 75, 90) for g in (-20.0, -40.0)}
    rd = next(x for x in variants[0].data["vehicles"] if x["name"] == "rd")
    assert rd["speed_kmh"] == 60 and rd["gap_m"] == -20.0
    data = tomllib.loads(variants[0].toml())  # the file written is the variant, exactly
    assert data == variants[0].data and data["name"] == variants[0].id


def test_random_axes_are_drawn_samples_times_from_the_seed(tmp_path: Path) -> None:
    text = ('base = "s1"\nsamples = 4\nseed = 7\n'
            '[[axes]]\npath = "driver.time_gap_s"\nrange = [1.0, 2.2]\n'
            '[[axes]]\npath = "host.speed_kmh"\nvalues = [70, 80]\n')
    a = load_spec(_spec(tmp_path, text)).variants()
    b = load_spec(_spec(tmp_path, text)).variants()
    assert [v.values for v in a] == [v.values for v in b]  # same seed, same draws
    assert len(a) == 8
    gaps = [v.values["driver.time_gap_s"] for v in a]
    assert all(1.0 <= g <= 2.2 for g in gaps)
    assert gaps[:4] == gaps[4:]  # every grid point gets the same draws
    other = load_spec(_spec(tmp_path, text.replace("seed = 7", "seed = 8"))).variants()
    assert [v.values for v in other] != [v.values for v in a]


def test_set_path_indexes_lists_and_names_what_is_missing() -> None:
    data = {"vehicles": [{"name": "lo", "events": [{"at_s": 1.0}]}]}
    set_path(data, "vehicles.lo.events.0.at_s", 2.0)
    assert data["vehicles"][0]["events"][0]["at_s"] == 2.0
    with pytest.raises(KeyError, match=r"no entry named 'xx'.*lo"):
        set_path(data, "vehicles.xx.speed_kmh", 1.0)
    with pytest.raises(KeyError, match="only 1 entries"):
        set_path(data, "vehicles.lo.events.3.at_s", 1.0)


@pytest.mark.parametrize(("text", "field", "problem"), [
    ('base = "s1"\nbogus = 1\n', "bogus", "unknown key"),
    ('controllers = ["lcacc"]\n', "base", "is required"),
    ('base = "nope"\n', "base", "no built-in scenario"),
    ('base = "s1"\ncontrollers = ["mpc"]\n', "controllers", "lcacc / acc"),
    ('base = "s1"\nsamples = -1\n', "samples", "must be >= 0"),
    ('base = "s1"\nseed = 1.5\n', "seed", "must be an integer"),
    ('base = "s1"\nprofile = "thesis"\n', "profile", "one of product, paper"),
    ('base = "s1"\n[[axes]]\npath = "host.speed_kmh"\nvalues = [1]\nstep = 2\n', "axes[0].step",
     "unknown key"),
    ('base = "s1"\n[[axes]]\npath = "host.speed_kmh"\nrange = [2, 1]\nvalues = [1]\n',
     "axes[0]", "exactly one of"),
    ('base = "s1"\nsamples = 2\n[[axes]]\npath = "host.speed_kmh"\nrange = [90, 80]\n',
     "axes[0].range", "lo < hi"),
    ('base = "s1"\n[[axes]]\npath = "driver.time_gap_s"\nrange = [1.0, 2.0]\n',
     "axes[0]", "samples > 0"),
    ('base = "s1"\n[[axes]]\npath = "vehicles.zz.speed_kmh"\nvalues = [1]\n',
     "axes[0].path", "no entry named 'zz'"),
    ('base = "s1"\n[[axes]]\npath = "host.speed_kmh"\nvalues = [80, 999]\n',
     "axes", "host.speed_kmh = 999 is no valid scenario"),
    ('base = "s1"\n[[axes]]\npath = "host.speed_kmh"\nvalues = [1]\n'
     '[[axes]]\npath = "host.speed_kmh"\nvalues = [2]\n', "axes[1].path", "already an axis"),
    ('base = "s1"\n[[axes]]\npath = "host..x"\nvalues = [1]\n', "axes[0].path", "dotted path"),
    ('base = "s1"\n[[axes]\n', "", "not valid TOML"),
])
def test_bad_specs_name_file_and_field(tmp_path: Path, text: str, field: str,
                                       problem: str) -> None:
    path = _spec(tmp_path, text)
    with pytest.raises(SpecError) as err:
        load_spec(path).variants()
    message = str(err.value)
    assert message.startswith(f"{path}: {field}"), message
    assert problem in message


def test_cli_exits_2_on_a_bad_spec(tmp_path: Path) -> None:
    path = _spec(tmp_path, 'base = "s1"\ncontrollers = []\n')
    res = CliRunner().invoke(main, ["sweep", str(path), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert f"{path}: controllers" in res.output
    assert not (tmp_path / "o").exists()


def test_cli_refuses_local_cluster_options_with_a_scheduler(tmp_path: Path) -> None:
    res = CliRunner().invoke(main, ["sweep", str(DATA / "small.toml"), "--out",
                                    str(tmp_path / "o"), "--scheduler", "tcp://127.0.0.1:1",
                                    "--workers", "2"])
    assert res.exit_code == 2 and "--scheduler" in res.output


def test_shipped_specs_are_valid() -> None:
    root = DATA.parents[2] / "sweeps"
    specs = sorted(root.glob("*.toml"))
    assert len([s for s in specs if load_spec(s).axes]) >= 2
    for path in specs:
        assert load_spec(path).variants()


SHIPPED = sorted((Path(__file__).resolve().parents[2] / "sweeps").glob("*.toml"))


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_every_shipped_sweep_spec_loads_and_its_variants_are_valid_scenarios(path: Path) -> None:
    variants = load_spec(path).variants()  # validates every variant as a scenario
    assert variants and len({v.id for v in variants}) == len(variants)


def test_the_profile_reaches_every_task_and_keys_it(tmp_path: Path) -> None:
    from hil.sweep.engine import tasks_for

    product = load_spec(_spec(tmp_path, 'base = "s1"\ncontrollers = ["lcacc", "acc"]\n'))
    paper = load_spec(_spec(tmp_path, 'base = "s1"\ncontrollers = ["lcacc", "acc"]\n'
                            'profile = "paper"\n'))
    assert product.profile == "product" and paper.profile == "paper"
    a, b = tasks_for(product, product.variants()), tasks_for(paper, paper.variants())
    assert {t["profile"] for t in a} == {"product"} and {t["profile"] for t in b} == {"paper"}
    # the same variant and controller under another calibration is another run to resume
    assert not {t["key"] for t in a} & {t["key"] for t in b}
