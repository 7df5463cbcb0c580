"""Figures as text: runs' (name, value) rows in aligned columns, a column a run."""

from __future__ import annotations


def columns(headers: list[str], runs: list[list[tuple[str, str]]]) -> str:
    """Runs' (name, value) rows as aligned text, a column a run under its header (none: no
    header line); a row the first run lacks is left out, a value another run lacks is blank."""
    names = [name for name, _ in runs[0]]
    values = [dict(rows) for rows in runs]
    width = max(len(name) for name in names)
    widths = [max(len(v) for v in run.values()) for run in values]
    lines = (
        [f"{'':<{width}}  " + "  ".join(f"{h:<{w}}" for h, w in zip(headers, widths, strict=True))]
        if headers
        else []
    )
    for name in names:
        cells = [f"{run.get(name, ''):<{w}}" for run, w in zip(values, widths, strict=True)]
        lines.append(f"{name:<{width}}  " + "  ".join(cells))
    return "\n".join(line.rstrip() for line in lines)
