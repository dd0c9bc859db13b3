"""What a run records about the software it ran with: versions, host and the git commit."""

from __future__ import annotations

import platform
import socket
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

PACKAGES_RECORDED = (
    "empc-dashboard",
    "numpy",
    "scipy",
    "torch",
    "casadi",
    "gymnasium",
    "stable-baselines3",
    "sb3-contrib",
    "pydantic",
    "sqlalchemy",
)
GIT_TIMEOUT_S = 5.0
PROJECT_ROOT = Path(__file__).resolve().parents[1]


def git_commit(root: Path = PROJECT_ROOT) -> tuple[str, bool | None]:
    """(commit hash or "unknown", whether the tree has uncommitted changes or None if unknown)."""
    try:
        head = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=GIT_TIMEOUT_S,
            check=True,
        ).stdout.strip()
        status = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=GIT_TIMEOUT_S,
            check=True,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown", None
    return (head or "unknown"), bool(status.strip())


def environment_info() -> dict[str, Any]:
    """What a run records about the software it ran with."""
    packages: dict[str, str | None] = {}
    for name in PACKAGES_RECORDED:
        try:
            packages[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            packages[name] = None
    commit, dirty = git_commit()
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "hostname": socket.gethostname(),
        "packages": packages,
        "git_commit": commit,
        "git_dirty": dirty,
    }
