"""Markdown tables that the benchmark scripts print and optionally save."""
from __future__ import annotations

import os


def emit(text: str, out: str | None = None) -> None:
    """Prints a table and, if `out` is a path, writes it there too (atomically, so a killed run leaves no half file)."""
    print(text)
    if out:
        tmp = f"{out}.tmp-{os.getpid()}"
        with open(tmp, "w") as f:
            f.write(text + "\n")
        os.replace(tmp, out)
