"""One line describing the machine a benchmark ran on (for every bench/ script's output)."""

from __future__ import annotations

from worker.runner.machine import machine_info

__all__ = ["machine_info"]
