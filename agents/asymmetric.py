"""An asymmetric actor-critic: a critic that sees the true state, an actor that does not.

PPO's critic is only used in training, to judge the actor's actions; nothing stops it from
reading what no vehicle can measure (Pinto et al., "Asymmetric actor critic for image-based
robot learning", 2018). With the adapter's ``privileged_critic`` the features a training
environment hands the model end in the environment's ``privileged`` vector (the true
platform-relative position and velocity, attitude, body rate, platform normal, rotor speeds
and last action; :data:`aerial_recovery_env.observation.PRIVILEGED_LAYOUT`), and
:class:`AsymmetricActorCriticPolicy` routes them:

* the **actor** (its MLP, its action head) is fed the first ``actor_features`` columns only:
  the observation features, exactly what a policy without the critic would see, so a
  cloned student's weights load into it unchanged and its actions cannot depend on the truth;
* the **critic** reads every column.

At evaluation (:class:`agents.checkpoint.SB3Policy`) the adapter fills the privileged
columns with zeros; the actor never reads them (``tests/test_asymmetric.py`` scrambles them
and checks the actions).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import (
    BaseFeaturesExtractor,
    FlattenExtractor,
    MlpExtractor,
)

__all__ = ["ActorSlice", "AsymmetricActorCriticPolicy", "SplitMlp", "widen_student_state"]


class ActorSlice(BaseFeaturesExtractor):
    """The first ``actor_features`` columns of a flat observation."""

    def __init__(self, observation_space: spaces.Box, actor_features: int) -> None:
        super().__init__(observation_space, features_dim=actor_features)
        self.n = actor_features

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return torch.flatten(observations, 1)[:, :self.n]


class SplitMlp(torch.nn.Module):
    """The actor's MLP on the actor's columns, the critic's on all of them."""

    def __init__(self, n_actor: int, n_all: int, net_arch: Any, activation_fn: Any,
                 device: Any) -> None:
        super().__init__()
        arch = net_arch if isinstance(net_arch, dict) else {"pi": net_arch, "vf": net_arch}
        pi = MlpExtractor(n_actor, {"pi": list(arch.get("pi", [])), "vf": []},
                          activation_fn, device)
        vf = MlpExtractor(n_all, {"pi": [], "vf": list(arch.get("vf", []))},
                          activation_fn, device)
        self.policy_net, self.value_net = pi.policy_net, vf.value_net
        self.latent_dim_pi, self.latent_dim_vf = pi.latent_dim_pi, vf.latent_dim_vf

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        raise RuntimeError("the asymmetric policy's actor and critic read different features: "
                           "call forward_actor / forward_critic")

    def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
        return self.policy_net(features)

    def forward_critic(self, features: torch.Tensor) -> torch.Tensor:
        return self.value_net(features)


class AsymmetricActorCriticPolicy(ActorCriticPolicy):
    """SB3's ``MlpPolicy`` with the actor reading the first ``actor_features`` columns of
    the observation and the critic all of them (see the module)."""

    def __init__(self, observation_space: spaces.Box, action_space: spaces.Space,
                 lr_schedule: Any, actor_features: int, **kwargs: Any) -> None:
        n_all = int(np.prod(observation_space.shape))
        if isinstance(actor_features, bool) or not isinstance(actor_features, int) \
                or not 1 <= actor_features < n_all:
            raise ValueError(f"actor_features must be an integer in [1, {n_all - 1}] (the "
                             f"observation has {n_all} columns), got {actor_features!r}")
        for key in ("features_extractor_class", "features_extractor_kwargs",
                    "share_features_extractor"):
            kwargs.pop(key, None)  # set here (a policy saved on its own passes them back)
        self.actor_features = actor_features
        super().__init__(observation_space, action_space, lr_schedule,
                         features_extractor_class=ActorSlice,
                         features_extractor_kwargs={"actor_features": actor_features},
                         share_features_extractor=False, **kwargs)

    def _build_mlp_extractor(self) -> None:
        self.vf_features_extractor = FlattenExtractor(self.observation_space)
        self.mlp_extractor = SplitMlp(self.actor_features,
                                      int(np.prod(self.observation_space.shape)),
                                      self.net_arch, self.activation_fn, self.device)


def widen_student_state(student: dict[str, Any], target: dict[str, Any]) -> dict[str, Any]:
    """A student's ``state_dict`` fitted to an asymmetric policy's: every tensor as the
    student has it, but the critic's first layer, whose inputs the privileged columns widen,
    keeps the student's weights on the observation's columns and zeros on the new ones (the
    critic starts as the student's, and the warm-up teaches it the rest)."""
    out = {}
    for key, value in target.items():
        old = student.get(key)
        if old is None:
            raise ValueError(f"--init-from: the student has no {key}")
        if old.shape == value.shape:
            out[key] = old.clone()
        elif old.dim() == 2 and old.shape[0] == value.shape[0] \
                and old.shape[1] < value.shape[1] and key.startswith("mlp_extractor.value_net"):
            wide = value.new_zeros(value.shape)
            wide[:, :old.shape[1]] = old
            out[key] = wide
        else:
            raise ValueError(f"--init-from: the student's {key} is {tuple(old.shape)}, the "
                             f"policy's {tuple(value.shape)}")
    return out
