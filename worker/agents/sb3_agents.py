"""The old home of the SB3-backed agents, now one module per adapter: ``sb3_base``
(``SB3Agent``), ``sb3_ddqn``, ``sb3_ppo``, ``sb3_recurrent_ppo`` (with ``recurrent_ppo_policy``
and ``lean_recurrent_ppo``), ``sb3_callbacks`` and ``sb3_vec_envs``.

Kept because ``ppo_lstm`` checkpoints saved before the split name their policy and features
extractor classes by this module (SB3 pickles them by reference): loading one imports them
from here. Import from the modules above instead.
"""

from __future__ import annotations

from worker.agents.recurrent_ppo_policy import FullyConnectedExtractor, SequenceStartLstmPolicy

__all__ = ["FullyConnectedExtractor", "SequenceStartLstmPolicy"]
