"""Torch network pieces shared by the agents that do not come from stable-baselines3."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch as th
import torch.nn.functional as F
from torch import nn


def mlp(
    input_size: int, hidden_sizes: Sequence[int], output_size: int | None = None
) -> nn.Sequential:
    """FC layers with ReLU after each hidden layer; a linear output layer when ``output_size``."""
    layers: list[nn.Module] = []
    width = input_size
    for size in hidden_sizes:
        layers += [nn.Linear(width, size), nn.ReLU()]
        width = size
    if output_size is not None:
        layers.append(nn.Linear(width, output_size))
    return nn.Sequential(*layers)


def mlp_output_size(input_size: int, hidden_sizes: Sequence[int]) -> int:
    return hidden_sizes[-1] if hidden_sizes else input_size


DEVICE = "cpu"  # every network of the learners, SB3's models included, runs on the CPU

# torch's fused CPU Adam: the same update rule, 1.4 ms instead of 2.4 ms per DQN update of the
# paper's 128-128-128 net at batch 64 on the 2-core dev machine; deterministic on one machine.
ADAM_OPTIONS: dict[str, Any] = {"fused": True}


def adam(parameters: Any, learning_rate: float) -> th.optim.Adam:
    return th.optim.Adam(parameters, lr=learning_rate, fused=True)


class LeanFusedAdam:
    """``th.optim.Adam(fused=True)`` with default betas, eps and no weight decay, without the
    optimiser's per-call Python machinery (hooks, grouping, state lookups): the same
    ``torch._fused_adam_`` kernel on the same tensors, so the update is bit-for-bit the same
    (``tests/agents/test_agents_speedups.py``). Gradients are passed in (from
    ``torch.autograd.grad``), so no ``.grad`` is stored and nothing needs zeroing.
    """

    def __init__(
        self,
        parameters: Sequence[th.Tensor],
        learning_rate: float,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ) -> None:
        self.parameters = list(parameters)
        self.learning_rate = float(learning_rate)
        self.beta1, self.beta2 = betas
        self.eps = eps
        # Adam's fused state: exp_avg, exp_avg_sq and a float32 step counter per parameter.
        self.exp_avgs = [
            th.zeros_like(p, memory_format=th.preserve_format) for p in self.parameters
        ]
        self.exp_avg_sqs = [
            th.zeros_like(p, memory_format=th.preserve_format) for p in self.parameters
        ]
        self.steps = [th.zeros((), dtype=th.float32) for _ in self.parameters]

    @staticmethod
    def can_step(optimizer: th.optim.Optimizer) -> bool:
        """Whether ``optimizer`` is one this class reproduces: ``Adam(fused=True)`` with one
        parameter group, no weight decay, amsgrad, maximize, capturable or differentiable."""
        if type(optimizer) is not th.optim.Adam or len(optimizer.param_groups) != 1:
            return False
        group = optimizer.param_groups[0]
        return (
            bool(group.get("fused"))
            and not any(
                group.get(option)
                for option in (
                    "weight_decay",
                    "amsgrad",
                    "maximize",
                    "capturable",
                    "differentiable",
                )
            )
            and not th.is_tensor(group["lr"])
        )

    @classmethod
    def sharing_state_of(cls, optimizer: th.optim.Adam) -> LeanFusedAdam:
        """A lean stepper of ``optimizer``'s parameters that keeps its state in ``optimizer``'s
        own state dict (the tensors ``Adam(fused=True)`` would create at its first step), so a
        saved ``optimizer.state_dict()`` holds the moments and step counts as before."""
        if not cls.can_step(optimizer):
            raise ValueError("LeanFusedAdam.sharing_state_of: needs one plain fused Adam group")
        group = optimizer.param_groups[0]
        lean = cls(group["params"], group["lr"], betas=group["betas"], eps=group["eps"])
        for index, parameter in enumerate(lean.parameters):
            state = optimizer.state[parameter]
            if state:  # the optimiser has stepped already: continue from its state
                lean.steps[index] = state["step"]
                lean.exp_avgs[index] = state["exp_avg"]
                lean.exp_avg_sqs[index] = state["exp_avg_sq"]
            else:
                state.update(
                    step=lean.steps[index],
                    exp_avg=lean.exp_avgs[index],
                    exp_avg_sq=lean.exp_avg_sqs[index],
                )
        return lean

    def step(self, gradients: Sequence[th.Tensor]) -> None:
        with th.no_grad():
            th._foreach_add_(self.steps, 1)
            th._fused_adam_(
                self.parameters,
                list(gradients),
                self.exp_avgs,
                self.exp_avg_sqs,
                [],
                self.steps,
                amsgrad=False,
                lr=self.learning_rate,
                beta1=self.beta1,
                beta2=self.beta2,
                weight_decay=0.0,
                eps=self.eps,
                maximize=False,
                grad_scale=None,
                found_inf=None,
            )


def clip_grad_norm_(gradients: Sequence[th.Tensor], max_norm: float) -> None:
    """``torch.nn.utils.clip_grad_norm_`` on gradient tensors instead of ``.grad`` fields: the
    same foreach norm, stacked total norm and clamped scale, so the same numbers bit for bit."""
    norms = th._foreach_norm(list(gradients), 2.0)
    total_norm = th.linalg.vector_norm(th.stack(list(norms)), 2.0)
    clip_coef = th.clamp(float(max_norm) / (total_norm + 1e-6), max=1.0)
    th._foreach_mul_(list(gradients), clip_coef)


class FunctionalMLP:
    """The forward pass of an ``mlp`` (Linear/ReLU ``nn.Sequential``) as plain ``F.linear`` and
    ``F.relu`` calls on the module's own parameter tensors: the same kernels as the module's
    forward without the per-module call overhead. ``load_state_dict`` and in-place edits of the
    module reach it (it holds the parameter tensors themselves)."""

    def __init__(self, network: nn.Sequential) -> None:
        self.layers: list[tuple[th.Tensor, th.Tensor, bool]] = []
        modules = list(network)
        for index, module in enumerate(modules):
            if isinstance(module, nn.Linear):
                relu = index + 1 < len(modules) and isinstance(modules[index + 1], nn.ReLU)
                self.layers.append((module.weight, module.bias, relu))
            elif not isinstance(module, nn.ReLU):
                raise TypeError(f"FunctionalMLP: unexpected layer {type(module).__name__}")

    def __call__(self, x: th.Tensor) -> th.Tensor:
        for weight, bias, relu in self.layers:
            x = F.linear(x, weight, bias)
            if relu:
                x = F.relu(x)
        return x


LSTMState = tuple[th.Tensor, th.Tensor]  # (h, c), each (1, batch, hidden)


class RecurrentQNetwork(nn.Module):
    """FC layers, then an LSTM (the paper's last hidden layer), then one Q-value per action."""

    def __init__(
        self,
        observation_size: int,
        hidden_sizes: Sequence[int],
        lstm_hidden_size: int,
        n_actions: int,
    ) -> None:
        super().__init__()
        self.encoder = mlp(observation_size, hidden_sizes)
        self.lstm = nn.LSTM(
            mlp_output_size(observation_size, hidden_sizes), lstm_hidden_size, batch_first=True
        )
        self.head = nn.Linear(lstm_hidden_size, n_actions)
        self.lstm_hidden_size = lstm_hidden_size

    def zero_state(self, batch_size: int = 1) -> LSTMState:
        shape = (1, batch_size, self.lstm_hidden_size)
        return th.zeros(shape), th.zeros(shape)

    def forward(
        self, observations: th.Tensor, state: LSTMState | None = None
    ) -> tuple[th.Tensor, LSTMState]:
        """Q-values (batch, time, actions) for observation sequences (batch, time, obs)."""
        batch, time = observations.shape[:2]
        features = self.encoder(observations.reshape(batch * time, -1)).reshape(batch, time, -1)
        if state is None:
            state = self.zero_state(batch)
        outputs, new_state = self.lstm(features, state)
        return self.head(outputs), new_state


def lstm_call(
    lstm: nn.LSTM, inputs: th.Tensor, state: tuple[th.Tensor, th.Tensor]
) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """The ``torch.lstm`` call ``nn.LSTM.forward`` makes for batched ``inputs`` with a given
    state, without the module's checks: (output, h, c), bit for bit the module's."""
    return th.lstm(
        inputs,
        state,
        lstm._flat_weights,  # type: ignore[arg-type]
        lstm.bias,
        lstm.num_layers,
        float(lstm.dropout),
        lstm.training,
        lstm.bidirectional,
        lstm.batch_first,
    )


class FunctionalRecurrentQ:
    """``RecurrentQNetwork.forward`` as plain calls on the network's own tensors: the encoder as
    ``FunctionalMLP``, the LSTM as ``lstm_call``, the head as ``F.linear`` (same kernels, so the
    same numbers; ``load_state_dict`` and in-place updates of the network reach it)."""

    def __init__(self, network: RecurrentQNetwork) -> None:
        self.encoder = FunctionalMLP(network.encoder)
        self.lstm = network.lstm
        self.head = network.head

    def __call__(self, observations: th.Tensor, state: LSTMState) -> tuple[th.Tensor, LSTMState]:
        batch, time = observations.shape[:2]
        features = self.encoder(observations.reshape(batch * time, -1)).reshape(batch, time, -1)
        outputs, h, c = lstm_call(self.lstm, features, state)
        return F.linear(outputs, self.head.weight, self.head.bias), (h, c)
