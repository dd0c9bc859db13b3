"""What every bench/ script shares: the machine line under its output, and writing its doc."""

from __future__ import annotations

import sys
from pathlib import Path

from worker.runner.machine import machine_info

__all__ = ["machine_info", "write_doc"]


def write_doc(output: Path, text: str, root: Path) -> None:
    """Write ``text`` to ``output`` through a temporary file: never a half-written doc."""
    output.parent.mkdir(parents=True, exist_ok=True)
    temporary = output.with_suffix(output.suffix + ".tmp")
    temporary.write_text(text)
    temporary.replace(output)
    print(f"wrote {output.relative_to(root)}", file=sys.stderr)
