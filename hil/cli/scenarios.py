"""`lcacc scenarios`: the built-in scenarios, one line each."""

from __future__ import annotations

import click


@click.command("scenarios")
def scenarios_command() -> None:
    """List the built-in scenarios, one line each."""
    from hil.scenario.schema import builtin_names, load_scenario

    names = builtin_names()
    width = max(len(n) for n in names)
    for name in names:
        sc = load_scenario(name)
        click.echo(f"{name:<{width}} {sc.duration_s:5.0f} s  {headline(sc.description)}")


def headline(description: str) -> str:
    """What a scenario tests, in one line: its description up to the first ': ' or '. ',
    past a one-word label ("Degradation: the Lo radar track is dropped ..." -> "the Lo radar
    track is dropped ...")."""
    text = " ".join(description.split())
    parts = _split_outside_parentheses(text, ": ")
    if len(parts) > 1 and " " not in parts[0]:
        parts = parts[1:]
    head = _split_outside_parentheses(parts[0], ". ")[0].rstrip(".")
    return head[:1].upper() + head[1:]


def _split_outside_parentheses(text: str, sep: str) -> list[str]:
    """``text.split(sep)``, but never inside (...)."""
    parts, depth, start, i = [], 0, 0, 0
    while i < len(text):
        c = text[i]
        depth += (c == "(") - (c == ")")
        if depth == 0 and text.startswith(sep, i):
            parts.append(text[start:i])
            start = i = i + len(sep)
            continue
        i += 1
    return [*parts, text[start:]]
