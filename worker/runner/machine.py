"""One line describing the machine a figure was measured on (benchmarks, the results report)."""

from __future__ import annotations

import os
import platform
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path

DEFAULT_PACKAGES: tuple[str, ...] = (
    "numpy",
    "casadi",
    "torch",
    "stable-baselines3",
    "sqlalchemy",
    "fastapi",
    "uvicorn",
)


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def memory_gib() -> float:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) / 2**20
    except OSError:
        pass
    return float("nan")


def package_versions(packages: Sequence[str] = DEFAULT_PACKAGES) -> dict[str, str]:
    """Installed version of each of ``packages`` (missing ones left out)."""
    versions = {}
    for name in packages:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return versions


def machine_info(packages: Sequence[str] = DEFAULT_PACKAGES, *, load: bool = True) -> str:
    """CPU model, cores, memory, OS, Python, package versions (and the load average now)."""
    versions = ", ".join(f"{k} {v}" for k, v in package_versions(packages).items())
    line = (
        f"{cpu_model()}, {os.cpu_count()} cores, {memory_gib():.0f} GiB, "
        f"{platform.system()} {platform.release()}, Python {platform.python_version()}; "
        f"{versions}"
    )
    if load:
        line += "; load average at start " + ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return line
