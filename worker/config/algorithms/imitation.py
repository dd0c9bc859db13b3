"""``imitation``: a small policy trained by DAgger to imitate a trigger teacher (beyond the paper).

The teacher is a ``lookahead`` (its settings are the ``teacher`` hyperparameters: model plant or
nominal, passes, horizon, base rule) or, with ``teacher.kind = base_rule``, the base rule alone
(a period, a threshold or a guarded threshold). The student is an MLP over what the env
observes (the ``features`` observation in the grids) and acts by one forward pass.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from worker.config.algorithm_spec import AlgorithmSpec, Hyperparameters
from worker.config.algorithms.lookahead import LookaheadHyperparameters

TEACHER_KINDS: tuple[str, ...] = ("lookahead", "base_rule")


class TeacherHyperparameters(LookaheadHyperparameters):
    """The teacher: a lookahead over its base rule, or (kind base_rule) the base rule itself."""

    kind: str = Field(
        "lookahead",
        pattern="^(" + "|".join(TEACHER_KINDS) + ")$",
        description="lookahead: the lookahead trigger with these settings labels every state "
        "(model plant: a clairvoyant teacher); base_rule: the base rule alone (a period, a "
        "threshold or a guarded threshold) is the teacher.",
    )


class ImitationHyperparameters(Hyperparameters):
    """DAgger: roll out the student (acting with the teacher with probability beta_i at
    iteration i), label every visited state with the teacher's choice, aggregate, refit."""

    teacher: TeacherHyperparameters = Field(
        default_factory=TeacherHyperparameters,
        description="The teacher whose choices label the visited states.",
    )
    episodes_per_iteration: int = Field(
        4,
        ge=1,
        le=1000,
        description="Training episodes per DAgger iteration; the data are refitted after each. "
        "The number of iterations is total_steps / (episodes_per_iteration x episode steps).",
    )
    beta_initial: float = Field(
        1.0,
        ge=0.0,
        le=1.0,
        description="Probability of acting with the teacher at iteration 0 (1: the first "
        "iteration is pure behaviour cloning).",
    )
    beta_final: float = Field(
        0.0, ge=0.0, le=1.0, description="Probability of acting with the teacher at the end."
    )
    beta_decay_iterations: int = Field(
        3,
        ge=1,
        le=10_000,
        description="Iterations over which beta moves linearly from beta_initial to beta_final "
        "(any two values in [0, 1]: a study searches them independently).",
    )
    hidden_sizes: list[Annotated[int, Field(ge=1, le=1024)]] = Field(
        default_factory=lambda: [64, 64],
        min_length=1,
        max_length=4,
        description="The student MLP's hidden layer sizes (ReLU).",
    )
    lstm_size: int | None = Field(
        None,
        ge=1,
        le=512,
        description="null: the MLP alone; a size: an LSTM of that size after the hidden layers "
        "(it carries its state through the episode and is refitted on whole episodes).",
    )
    epochs: int = Field(
        20, ge=1, le=1000, description="Passes over the aggregated data at each refit."
    )
    batch_size: int = Field(
        256,
        ge=1,
        le=65_536,
        description="Labelled states per minibatch of the refit (LSTM: whole episodes, at "
        "least one, about this many states).",
    )
    learning_rate: float = Field(1e-3, gt=0.0, le=1.0, description="Adam learning rate.")
    max_samples: int = Field(
        200_000,
        ge=100,
        le=10_000_000,
        description="Most labelled states kept (the oldest are dropped beyond it; LSTM: whole "
        "episodes).",
    )


SPECS: tuple[AlgorithmSpec, ...] = (
    AlgorithmSpec(
        name="imitation",
        description="DAgger imitation of a lookahead teacher (or of a base rule): an MLP that "
        "acts by one forward pass; the teacher's simulation is paid in training only.",
        learned=True,
        hyperparameters=ImitationHyperparameters,
        # 40 episodes of 100 steps: 10 DAgger iterations of 4 episodes (docs/agents.md: the
        # plant lookahead teacher's labelling is what a run's time goes to).
        default_total_steps=4_000,
        # Measured: one headroom-grid run (rho_c = 0.01, plant teacher, safe arm, v20t50) on the
        # shared 2-core machine (docs/grids.md, "headroom").
        paper_budget_seconds=170.0,
        display_name="imitation",
        # After the lookahead it imitates.
        order=13,
        family="imitation",
        test_hyperparameters={
            "teacher": {"kind": "base_rule", "base_rule": "periodic", "base_period_steps": 3},
            "episodes_per_iteration": 2,
            "hidden_sizes": [16],
            "epochs": 2,
            "batch_size": 32,
        },
    ),
)
