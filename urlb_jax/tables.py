"""Markdown tables that the benchmark scripts print and optionally save, and what they measure of XLA."""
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


def xla_temp_mb(compiled) -> float:
    """XLA's temporary buffer size of a compiled call in MB (NaN where the backend does not report it).

    Buffers that a donated argument aliases do not count; a copy of one would (e.g. a replay copied per chunk)."""
    stats = compiled.memory_analysis()
    return stats.temp_size_in_bytes / 1e6 if stats is not None else float("nan")
