"""The sb3-contrib code the lean recurrent PPO re-implements is the code of the pinned version.

``worker/agents/lean_recurrent_ppo.py`` overrides ``RecurrentPPO.collect_rollouts`` with a
copy of it that runs the same computation through ``LeanRolloutForward`` (which mirrors the
policy's ``forward`` and ``predict_values``) and ``_add_to_rollout_buffer`` (which mirrors
``RecurrentRolloutBuffer.add``); ``recurrent_ppo_policy.SequenceStartLstmPolicy`` overrides
``_process_sequence``. A new sb3-contrib can change any of them without a test noticing a
difference in the lean path, so their sources are pinned by digest here, beside the version
pin in ``pyproject.toml``.
"""

from __future__ import annotations

import hashlib
import inspect
import tomllib
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

import pytest
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.buffers import RecurrentRolloutBuffer
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy

ROOT = Path(__file__).resolve().parents[2]
PINNED_VERSION = "2.9.2"
# sha256 of inspect.getsource(...) under sb3-contrib PINNED_VERSION.
OVERRIDDEN_SOURCES: dict[str, tuple[Callable[..., Any], str]] = {
    "RecurrentPPO.collect_rollouts": (
        RecurrentPPO.collect_rollouts,
        "8a5c6a8c7a45346f0984260661c6d9a061a96b8d6268781d3b89685c59e44260",
    ),
    "RecurrentActorCriticPolicy._process_sequence": (
        RecurrentActorCriticPolicy._process_sequence,
        "aa617e180d34e719a99d305b3956db5abd7fb151e3c7306f3b011b6e822acd69",
    ),
    "RecurrentActorCriticPolicy.forward": (
        RecurrentActorCriticPolicy.forward,
        "3e4752ec0b3538ff020dabb4edf4594d2148e2f33f4d7ea53d292e90c256828d",
    ),
    "RecurrentActorCriticPolicy.predict_values": (
        RecurrentActorCriticPolicy.predict_values,
        "a9e9660d7126fa583a5f09cd16be8c2621acaa0970d8c58bf291dd5d1eb9aa1e",
    ),
    "RecurrentRolloutBuffer.add": (
        RecurrentRolloutBuffer.add,
        "cf1f6de7cedf8ea20b9d1ff5b16110064fa2302bb52de6b36c276f35f0032cb0",
    ),
}
WHAT_TO_DO = (
    "sb3-contrib changed code that worker/agents/lean_recurrent_ppo.py (LeanRecurrentPPO."
    "collect_rollouts, LeanRolloutForward, _add_to_rollout_buffer) or recurrent_ppo_policy.py "
    "re-implements. Read the upstream diff, port it into those copies, run "
    "tests/agents/test_agents_speedups.py (bit for bit against sb3-contrib's own RecurrentPPO), "
    "then record the new version here and in pyproject.toml and the new digests here."
)


def test_pyproject_pins_the_sb3_contrib_version_the_override_was_written_for() -> None:
    dependencies = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    assert f"sb3-contrib=={PINNED_VERSION}" in dependencies


def test_the_installed_sb3_contrib_is_the_pinned_one() -> None:
    installed = metadata.version("sb3-contrib")
    assert installed == PINNED_VERSION, f"sb3-contrib {installed} installed: {WHAT_TO_DO}"


@pytest.mark.parametrize("name", sorted(OVERRIDDEN_SOURCES))
def test_the_overridden_sb3_contrib_source_is_unchanged(name: str) -> None:
    function, digest = OVERRIDDEN_SOURCES[name]
    source = inspect.getsource(function)
    assert hashlib.sha256(source.encode()).hexdigest() == digest, f"{name}: {WHAT_TO_DO}"
