"""The command line shared by the table generators: print a table, or check/rewrite the region
of a markdown file that holds it (tools/dbc_table.py, tools/expectation_table.py)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path


def region_main(doc: str, tool: str, what: str, render: Callable[[], str],
                up_to_date: Callable[[str], bool], replace: Callable[[str, str], str],
                argv: list[str] | None = None) -> int:
    """Print ``render()``; ``--check FILE``: exit 1 if its region is stale; ``--write FILE``:
    rewrite the region. Exit 2 with one line on an unreadable file or a missing region."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--check", metavar="FILE", help="exit 1 if FILE's table region is stale")
    group.add_argument("--write", metavar="FILE", help="rewrite FILE's table region")
    args = parser.parse_args(argv)
    try:
        if args.check:
            if up_to_date(Path(args.check).read_text(encoding="utf-8")):
                return 0
            print(f"{args.check}: {what} out of date; run python {tool} --write {args.check}",
                  file=sys.stderr)
            return 1
        if args.write:
            path = Path(args.write)
            path.write_text(replace(path.read_text(encoding="utf-8"), render()),
                            encoding="utf-8")
            return 0
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(render())
    return 0
