"""The README's headline tables are the code's output: a test measures a table and either checks
the README's copy against it (each number within its tolerance) or, with VELKIN_WRITE_README=1,
writes it there.

A table sits in the README between `<!-- table NAME -->` and `<!-- end table NAME -->`, inside
a fenced block."""

from __future__ import annotations

import math
import os
import re

from paths import REPO

README = REPO / "README.md"
NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e-?\d+)?|nan|True|False")


def _block(text: str, name: str) -> tuple[int, int]:
    """Where the fenced table NAME's lines start and end in the README's text."""
    begin, end = f"<!-- table {name} -->\n```\n", f"```\n<!-- end table {name} -->"
    start = text.index(begin) + len(begin)
    return start, text.index(end, start)


def _close(readme: str, measured: str, relative: float) -> bool:
    """Whether two printed figures agree: within `relative` of each other, or one unit of the
    last digit printed."""
    if readme == measured:
        return True
    try:
        a, b = float(readme), float(measured)
    except ValueError:
        return False
    if math.isnan(a) or math.isnan(b):
        return False
    unit = 10.0 ** -len(readme.split(".")[1]) if "." in readme else 1.0
    return abs(a - b) <= max(relative * abs(b), unit * 1.000001)


def drift(name: str, table: str, *, relative: float = 0.02) -> list[str]:
    """The README's table NAME against the measured one: the lines that differ beyond the
    tolerance (none: it holds). With VELKIN_WRITE_README=1 it writes the measured table."""
    text = README.read_text()
    start, end = _block(text, name)
    if os.environ.get("VELKIN_WRITE_README") == "1":
        README.write_text(text[:start] + table.rstrip() + "\n" + text[end:])
        return []
    ours, theirs = text[start:end].rstrip().splitlines(), table.rstrip().splitlines()
    if len(ours) != len(theirs):
        return [f"the README's table {name} has {len(ours)} lines, the measured {len(theirs)}"]
    problems = []
    for old, new in zip(ours, theirs, strict=True):
        old_figures, new_figures = NUMBER.findall(old), NUMBER.findall(new)
        same_labels = NUMBER.sub("#", old).split() == NUMBER.sub("#", new).split()
        same_figures = len(old_figures) == len(new_figures) and all(
            _close(a, b, relative) for a, b in zip(old_figures, new_figures, strict=True)
        )
        if not (same_labels and same_figures):
            problems.append(f"README: {old!r}\nmeasured: {new!r}")
    return problems
