"""What a re-evaluation of a stored run starts from: its config and its checkpoint files.

Shared by ``empc evaluate`` and ``POST /api/runs/{id}/evaluations``; the caller builds the new
config with ``worker.config.reevaluation_config`` (``db`` never imports the worker, so whether
an algorithm is learned is the caller's to say). ``ReevaluationRefused`` (``db.errors``, re-exported
here) says why a run has nothing to re-evaluate.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from db.errors import ReevaluationRefused
from db.models import Artifact, Run, RunStatus

__all__ = [
    "CHECKPOINT_KINDS",
    "ReevaluationRefused",
    "reevaluation_checkpoints",
    "reevaluation_source",
]

# Artifact kinds a re-evaluation scores (the final weights and the validation-selected ones).
CHECKPOINT_KINDS: tuple[str, ...] = ("final", "best")


def reevaluation_checkpoints(
    session: Session, run: Run, data_dir: Path, *, learned: bool
) -> dict[str, str]:
    """The checkpoints a re-evaluation of ``run`` scores: kind -> path relative to ``data_dir``.

    Only a succeeded learned run (``learned``: its algorithm is a learned one) that is not
    itself a re-evaluation, whose current attempt saved a final checkpoint (and maybe a best
    one) with the files still on disk, has them; otherwise ``ReevaluationRefused`` says why.
    """
    config = run.config if isinstance(run.config, dict) else {}
    if run.source_run_id is not None or config.get("reevaluation"):
        source = f" of run {run.source_run_id}" if run.source_run_id is not None else ""
        raise ReevaluationRefused(
            f"run {run.id} is a re-evaluation{source}: re-evaluate the trained run instead"
        )
    if not learned:
        raise ReevaluationRefused(
            f"run {run.id} is a {run.algorithm} baseline: it has no model to re-evaluate"
        )
    if run.status != RunStatus.SUCCEEDED.value:
        raise ReevaluationRefused(
            f"run {run.id} is {run.status}: only a succeeded run can be re-evaluated"
        )
    artifacts = session.scalars(
        select(Artifact)
        .where(
            Artifact.run_id == run.id,
            Artifact.attempt == run.attempt,
            Artifact.kind.in_(CHECKPOINT_KINDS),
        )
        .order_by(Artifact.id)
    ).all()
    checkpoints = {artifact.kind: artifact.path for artifact in artifacts}  # the newest wins
    if "final" not in checkpoints:  # the re-evaluation scores the final model, and best if any
        raise ReevaluationRefused(f"run {run.id} saved no final checkpoint")
    root = data_dir.resolve()
    for kind, path in checkpoints.items():
        full = (root / path).resolve()
        if root not in full.parents or not full.is_file():
            raise ReevaluationRefused(f"run {run.id}: the file of its {kind} checkpoint is missing")
    return checkpoints


def reevaluation_source(
    session: Session, run: Run, data_dir: Path, *, learned: bool
) -> tuple[dict[str, Any], dict[str, str]]:
    """(config JSON, checkpoints) of ``run`` for ``worker.config.reevaluation_config``."""
    checkpoints = reevaluation_checkpoints(session, run, data_dir, learned=learned)
    return dict(run.config or {}), checkpoints
