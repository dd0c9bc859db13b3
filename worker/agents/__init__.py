"""Learned trigger policies (paper Table I and combinations), trained on the eMPC env.

- ``registry``: algorithm name -> agent class; ``LearnedTriggerPolicy`` adapts an agent to the
  ``TriggerPolicy`` protocol so that ``worker.empc.evaluation.evaluate`` evaluates it.
- ``learning.train_learned``: the training driver behind ``worker.runner.training.train``.
- agents: ``ddqn``/``ddqn_per`` (``ddqn.DoubleDQN`` + ``prioritized_replay``), ``ddqn_lstm``/
  ``ddqn_lstm_per`` (``recurrent_ddqn`` + ``sequence_replay``), ``ppo``/``ppo_lstm``
  (``sb3_agents``), ``sac`` (``discrete_sac``), ``lstdq`` (``lstdq``).

Importing this package imports nothing heavy; the submodules pull torch and stable-baselines3.
"""
