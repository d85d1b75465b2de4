"""`lcacc sweep`: every variant of a sweep spec on Dask."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from lcacc_ecu.cli_options import ConfigError


@click.command("sweep")
@click.argument("spec", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              required=True, help="Results folder (results.parquet/.csv, report.md, ...).")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="LocalCluster worker processes (default: CPU count).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Join this Dask cluster (tcp://HOST:PORT) instead of starting one.")
@click.option("--resume", is_flag=True, help="Skip the runs whose rows are already in --out.")
@click.option("--dashboard", default=None, metavar="ADDRESS",
              help="LocalCluster: serve Dask's dashboard here (e.g. 127.0.0.1:8787).")
@click.option("--quiet", "-q", is_flag=True, help="No progress, only the verdict.")
def sweep_command(spec: Path, out_dir: Path, workers: int | None, scheduler: str | None,
                  resume: bool, dashboard: str | None, quiet: bool) -> None:
    """Run every variant of the sweep SPEC (TOML, docs/sweeps.md) on Dask, in-process runs.

    Exit 0 all runs passed, 1 any failed or errored, 2 bad spec or engine error.
    """
    from hil.sweep.engine import EngineError, SweepOptions, run_sweep
    from hil.sweep.spec import SpecError, load_spec
    from lcacc_ecu.entry import interrupt_as_exception

    interrupt_as_exception()  # Ctrl-C: the except below keeps the finished rows and says so

    if scheduler and (workers or dashboard):
        raise click.UsageError("--workers/--dashboard start a LocalCluster; with --scheduler the "
                               "cluster's own workers (and dashboard) serve the sweep")
    try:
        sweep_spec = load_spec(spec)
        opts = SweepOptions(out_dir, workers, scheduler, resume, dashboard, progress=not quiet)
        result = run_sweep(sweep_spec, opts, lambda text: click.echo(text, err=True))
    except (SpecError, EngineError) as exc:
        raise ConfigError(str(exc)) from exc
    except KeyboardInterrupt:
        click.echo(f"sweep: interrupted; the finished runs are kept in {out_dir / 'rows'} "
                   "(--resume goes on with the rest)", err=True)
        sys.exit(130)
    s = result.stats
    click.echo(f"sweep: {s['runs']} runs ({s['variants']} variants): {s['passed']} passed, "
               f"{s['failed']} failed, {s['errors']} errors in {s['wall_s']:.1f} s "
               f"-> {out_dir / 'report.md'}")
    sys.exit(result.exit_code)
