"""Markdown tables that the benchmark scripts print and optionally save."""
from __future__ import annotations

import os


def save(text: str, out: str | None) -> None:
    """Writes a table to `out` if it is a path, atomically (a run killed mid-write leaves the previous table)."""
    if out:
        tmp = f"{out}.tmp-{os.getpid()}"
        with open(tmp, "w") as f:
            f.write(text + "\n")
        os.replace(tmp, out)


def emit(text: str, out: str | None = None) -> None:
    """Prints a table and saves it to `out` (see `save`)."""
    print(text)
    save(text, out)


def markdown(header: list[str], rows: list[list[str]], preamble: str | None = None) -> str:
    """A markdown table (cells already formatted), after an optional preamble line and a blank line."""
    lines = [preamble, ""] if preamble is not None else []
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)
