"""An ensemble of students as one policy: the mean of several students' actions.

Behaviour cloning on the same demonstrations gives a different student for each seed (the
network's initial weights and the order of the minibatches), and on the windy missions the
closed-loop success of those students spreads far wider than their training losses do
(docs/results.md, "Students cloned from the reference"). The mean of their commands averages that
spread out: :func:`merge_weights` makes one SB3 policy whose action mean is exactly the
mean of the students' (to float rounding), so an ensemble is an ordinary PPO checkpoint that
``evaluate`` scores, the shipped-agent registry lists and ``--init-from`` fine-tunes.

:class:`EnsemblePolicy` is SB3's ``MlpPolicy`` with ``members`` actor networks side by side
(:class:`EnsembleMlp`): each reads the whole observation, their last layers are concatenated,
and the action head maps the concatenation to the action. :func:`merge_weights` copies
student ``k``'s network into member ``k`` and sets the head to ``[W_1 ... W_K] / K`` with the
mean of their biases, so the head's output is ``mean_k (W_k h_k + b_k)``; the critic and the
action noise are the first student's. The students must share their observation
normalisation (they were fitted on the same demonstrations), adapter, network shape and
spaces.
"""

from __future__ import annotations

from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import MlpExtractor

__all__ = ["MAX_MEMBERS", "EnsembleMlp", "EnsemblePolicy", "merge_weights"]

MAX_MEMBERS = 16


def check_members(members: Any) -> int:
    if isinstance(members, bool) or not isinstance(members, int) \
            or not 2 <= members <= MAX_MEMBERS:
        raise ValueError(f"an ensemble's members must be an integer in [2, {MAX_MEMBERS}], "
                         f"got {members!r}")
    return members


class EnsembleMlp(torch.nn.Module):
    """``members`` actor MLPs on the same features (their outputs concatenated) beside one
    critic MLP."""

    def __init__(self, n_features: int, members: int, net_arch: Any, activation_fn: Any,
                 device: Any) -> None:
        super().__init__()
        arch = net_arch if isinstance(net_arch, dict) else {"pi": net_arch, "vf": net_arch}
        pi = [MlpExtractor(n_features, {"pi": list(arch.get("pi", [])), "vf": []},
                           activation_fn, device) for _ in range(members)]
        vf = MlpExtractor(n_features, {"pi": [], "vf": list(arch.get("vf", []))},
                          activation_fn, device)
        self.members = torch.nn.ModuleList(m.policy_net for m in pi)
        self.value_net = vf.value_net
        self.latent_dim_pi = members * pi[0].latent_dim_pi
        self.latent_dim_vf = vf.latent_dim_vf

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
        return torch.cat([m(features) for m in self.members], dim=1)

    def forward_critic(self, features: torch.Tensor) -> torch.Tensor:
        return self.value_net(features)


class EnsemblePolicy(ActorCriticPolicy):
    """SB3's ``MlpPolicy`` with ``members`` actor networks whose concatenated outputs the
    action head reads (see the module)."""

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space,
                 lr_schedule: Any, members: int, **kwargs: Any) -> None:
        self.members = check_members(members)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = EnsembleMlp(self.features_dim, self.members, self.net_arch,
                                         self.activation_fn, self.device)


def merge_weights(students: list[dict[str, torch.Tensor]],
                  target: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The ``state_dict`` of an :class:`EnsemblePolicy` (``target``: its own, for the
    shapes) whose action mean is the mean of ``students``' (``MlpPolicy`` state dicts)."""
    k = len(students)
    out: dict[str, torch.Tensor] = {}
    prefix = "mlp_extractor.policy_net."
    for key, value in target.items():
        if key.startswith("mlp_extractor.members."):
            index, rest = key[len("mlp_extractor.members."):].split(".", 1)
            source = students[int(index)].get(prefix + rest)
        elif key == "action_net.weight":
            source = torch.cat([s[key] for s in students], dim=1) / k
        elif key == "action_net.bias":
            source = torch.stack([s[key] for s in students]).mean(dim=0)
        else:  # the critic, the action noise, the extractor: the first student's
            source = students[0].get(key)
        if source is None or source.shape != value.shape:
            got = "nothing" if source is None else tuple(source.shape)
            raise ValueError(f"ensemble: the students' {key} is {got}, the ensemble's "
                             f"{tuple(value.shape)} (students of another network shape?)")
        out[key] = source.clone()
    return out
