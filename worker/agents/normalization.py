"""Running observation normalisation (``observation.normalize``), shared by every learner.

The SB3 learners (``ddqn``, ``ddqn_per``, ``ppo``, ``ppo_lstm``) train inside SB3's
``VecNormalize(norm_obs=True, norm_reward=False)``; the custom learners (``ddqn_lstm*``,
``sac``, ``lstdq``) update an ``ObservationNormalizer`` with every observation of their
training env (``EpisodeDriver``). Both use SB3's ``RunningMeanStd`` and the same formula,
``clip((obs - mean) / sqrt(var + epsilon), -clip, clip)`` as float32, and both save the
statistics inside the checkpoint file. Evaluation applies them frozen (never updated).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.running_mean_std import RunningMeanStd

CLIP_OBSERVATION = 10.0  # VecNormalize's default clip_obs
EPSILON = 1e-8  # VecNormalize's default epsilon
# The member of an SB3 checkpoint zip holding the statistics (SB3's loader ignores it).
SB3_ZIP_MEMBER = "empc_observation_normalizer.json"


class ObservationNormalizer:
    """Running mean/std of observations; ``normalize`` never updates them."""

    def __init__(
        self,
        size: int,
        *,
        clip: float = CLIP_OBSERVATION,
        epsilon: float = EPSILON,
        rms: RunningMeanStd | None = None,
    ) -> None:
        # ``rms`` may be a live VecNormalize's obs_rms (updated by VecNormalize in place).
        self.rms = rms if rms is not None else RunningMeanStd(shape=(size,))
        self.clip = float(clip)
        self.epsilon = float(epsilon)

    def update(self, observation: np.ndarray) -> None:
        """Add one observation to the statistics (as VecNormalize does with its one env)."""
        self.rms.update(np.asarray(observation, dtype=np.float32).reshape(1, -1))

    def normalize(self, observation: np.ndarray) -> np.ndarray:
        """``observation`` normalised by the current statistics (VecNormalize.normalize_obs)."""
        normalized = np.clip(
            (observation - self.rms.mean) / np.sqrt(self.rms.var + self.epsilon),
            -self.clip,
            self.clip,
        )
        return np.asarray(normalized, dtype=np.float32)

    def state(self) -> dict[str, Any]:
        """Plain JSON data (float64 values round-trip exactly)."""
        return {
            "mean": np.asarray(self.rms.mean, dtype=np.float64).tolist(),
            "var": np.asarray(self.rms.var, dtype=np.float64).tolist(),
            "count": float(self.rms.count),
            "clip": self.clip,
            "epsilon": self.epsilon,
        }

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> ObservationNormalizer:
        mean = np.asarray(state["mean"], dtype=np.float64)
        normalizer = cls(len(mean), clip=state["clip"], epsilon=state["epsilon"])
        normalizer.rms.mean = mean
        normalizer.rms.var = np.asarray(state["var"], dtype=np.float64)
        normalizer.rms.count = float(state["count"])
        return normalizer


def load_normalizer(state: dict[str, Any] | None) -> ObservationNormalizer | None:
    """The normaliser of a checkpoint's saved ``state`` (None: the run did not normalise)."""
    return None if state is None else ObservationNormalizer.from_state(state)


def write_into_zip(path: Path, normalizer: ObservationNormalizer) -> None:
    """Add the statistics to an SB3 checkpoint zip (``SB3_ZIP_MEMBER``)."""
    with zipfile.ZipFile(path, "a") as archive:
        archive.writestr(SB3_ZIP_MEMBER, json.dumps(normalizer.state()))


def read_from_zip(path: Path) -> ObservationNormalizer | None:
    """The statistics stored in an SB3 checkpoint zip, or None when it has none."""
    with zipfile.ZipFile(path) as archive:
        if SB3_ZIP_MEMBER not in archive.namelist():
            return None
        return ObservationNormalizer.from_state(json.loads(archive.read(SB3_ZIP_MEMBER)))
