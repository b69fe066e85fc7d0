"""PPO and SAC agents built from versioned configuration files.

A configuration (``agents/configs/{algo}-{observation}.json``, or any file of the same form)
names the algorithm, the observation mode, the :class:`~agents.adapter.AdapterConfig`, the
changes a residual agent makes to it, scenario overrides used only while training (e.g. the
camera off for a state agent that does not read the tag fields: the episodes are the same,
the steps 5x cheaper), observation / reward normalisation, the network and the algorithm's
hyperparameters. ``format`` and ``version`` identify the schema; a file of another version is
refused with the reason.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from baselines.mission import PHASES
from baselines.settings import setting_names

from .adapter import AdapterConfig

CONFIG_FORMAT = "aerial-recovery-agent"
CONFIG_VERSION = 1
CONFIG_DIR = Path(__file__).parent / "configs"
ALGORITHMS: dict[str, str] = {"ppo": "stable_baselines3:PPO", "sac": "stable_baselines3:SAC"}
"""Learning algorithms by config/CLI name: ``module:Class`` of an SB3-compatible class."""


def register_algorithm(name: str, class_path: str) -> None:
    """Make ``name`` an algorithm choice (``class_path`` as ``module:Class``; a config for it
    goes in ``agents/configs/{name}-{observation}.json``)."""
    if ":" not in class_path:
        raise ValueError(f"class_path must read 'module:Class', got {class_path!r}")
    ALGORITHMS[name] = class_path
OBSERVATIONS = ("state", "vision")
ACTIVATIONS = ("tanh", "relu", "elu")
_KEYS = {"format", "version", "algo", "observation", "adapter", "residual_adapter",
         "train_overrides", "normalize", "policy", "hyperparameters", "imitation"}
IMITATION_DEFAULTS: dict[str, Any] = {
    "demos": 40, "rounds": 4, "round_episodes": 20, "beta": 0.5, "beta_decay": 0.5,
    "epochs": 30, "round_epochs": 10, "batch_size": 256, "learning_rate": 1e-3,
    "phase_weights": {}, "labeller": {}, "round_labeller": {}, "demo_noise": 0.0,
    "label_landed": False, "demo_success_only": False}
"""The ``imitation`` section's settings (:mod:`train.imitate`): demonstration episodes,
DAgger rounds and episodes per round, the expert's share of the decisions in the first
round and its decay per round, BC epochs on the demonstrations and per round, batch size
and learning rate, the loss's weight per reference phase (``{"land": 4}``; others 1),
settings of the labelling reference (``PolicyConfig`` fields, ``{"steady_time": 0.5}``)
and those it takes on top of them in the DAgger rounds only, where the student flies
(``{"mpc.anchor_distance": 0.2}``: the demonstrations are the labeller's own flights),
the standard deviation of the noise added to the expert's decisions while it records
demonstrations, in units of the agent's output (0: none; the labels stay the clean advice),
and whether the rows after the expert's land detector has fired are kept (its advice there
is to idle the motors: what a student on the platform must learn to do, or, without a land
detector of its own, it keeps thrust on and bounces until the contact times out), and
whether only the demonstrations the expert landed are kept (filtered behaviour cloning:
where the expert fails often, as in turbulence, its failed touchdowns are advice too; the
DAgger rounds' relabelled episodes are kept whatever their outcome)."""


def default_config_path(algo: str, observation: str) -> Path:
    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algo!r}; choose one of {', '.join(ALGORITHMS)}")
    if observation not in OBSERVATIONS:
        raise ValueError(f"unknown observation {observation!r}; choose one of "
                         f"{', '.join(OBSERVATIONS)}")
    return CONFIG_DIR / f"{algo}-{observation}.json"


def read_json(path: str | Path, what: str) -> Any:
    """The JSON document at ``path``; a clear ValueError naming ``what`` it should be."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except OSError as e:
        raise ValueError(f"cannot read {what} {path}: {e}") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{what} {path} is not valid JSON: {e}") from None


def load_config(path: str | Path) -> dict[str, Any]:
    """Read and check an agent configuration file."""
    return check_config(read_json(path, "agent config"), str(path))


def check_config(cfg: Any, where: str = "agent config") -> dict[str, Any]:
    if not isinstance(cfg, dict) or cfg.get("format") != CONFIG_FORMAT:
        raise ValueError(f"{where}: not an agent configuration (format must be "
                         f"{CONFIG_FORMAT!r})")
    if cfg.get("version") != CONFIG_VERSION:
        raise ValueError(f"{where}: config version {cfg.get('version')!r} is not supported; "
                         f"this release reads version {CONFIG_VERSION}")
    unknown = sorted(set(cfg) - _KEYS)
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {', '.join(unknown)}")
    if cfg.get("algo") not in ALGORITHMS:
        raise ValueError(f"{where}: algo must be one of {', '.join(ALGORITHMS)}")
    if cfg.get("observation") not in OBSERVATIONS:
        raise ValueError(f"{where}: observation must be one of {', '.join(OBSERVATIONS)}")
    AdapterConfig.from_dict(cfg.get("adapter", {}))
    imitation_settings(cfg, where)
    act = cfg.get("policy", {}).get("activation", "tanh")
    if act not in ACTIVATIONS:
        raise ValueError(f"{where}: policy.activation must be one of {', '.join(ACTIVATIONS)}")
    if "ensemble" in cfg.get("policy", {}):
        from .ensemble import check_members

        try:
            check_members(cfg["policy"]["ensemble"])
        except ValueError as e:
            raise ValueError(f"{where}: policy.ensemble: {e}") from None
        if cfg["algo"] != "ppo" or cfg["observation"] != "state":
            raise ValueError(f"{where}: policy.ensemble (students side by side, "
                             "agents.ensemble) is for ppo on state observations")
    return cfg


def imitation_settings(cfg: dict[str, Any], where: str = "agent config") -> dict[str, Any]:
    """The ``imitation`` section with its defaults, checked."""
    im = cfg.get("imitation", {})
    unknown = sorted(set(im) - set(IMITATION_DEFAULTS))
    if unknown:
        raise ValueError(f"{where}: unknown imitation setting(s) {', '.join(unknown)}; "
                         f"allowed: {', '.join(IMITATION_DEFAULTS)}")
    out = {**IMITATION_DEFAULTS, **im}
    for key in ("demos", "epochs", "batch_size"):
        if not isinstance(out[key], int) or out[key] < 1:
            raise ValueError(f"{where}: imitation.{key} must be an integer >= 1, "
                             f"got {out[key]!r}")
    for key in ("rounds", "round_episodes", "round_epochs"):
        if not isinstance(out[key], int) or out[key] < 0:
            raise ValueError(f"{where}: imitation.{key} must be an integer >= 0, "
                             f"got {out[key]!r}")
    for key in ("beta", "beta_decay"):
        if not 0.0 <= float(out[key]) <= 1.0:
            raise ValueError(f"{where}: imitation.{key} must lie in [0, 1], got {out[key]!r}")
    for key in ("label_landed", "demo_success_only"):
        if not isinstance(out[key], bool):
            raise ValueError(f"{where}: imitation.{key} must be true or false, got "
                             f"{out[key]!r}")
    noise = out["demo_noise"]
    if isinstance(noise, bool) or not isinstance(noise, (int, float)) \
            or not 0.0 <= noise <= 1.0:
        raise ValueError(f"{where}: imitation.demo_noise must lie in [0, 1], got {noise!r}")
    if not 0.0 < float(out["learning_rate"]) <= 1.0:
        raise ValueError(f"{where}: imitation.learning_rate must lie in (0, 1], "
                         f"got {out['learning_rate']!r}")
    allowed = setting_names()
    for key in ("labeller", "round_labeller"):
        lab = out[key]
        bad = sorted(set(lab) - allowed) if isinstance(lab, dict) else ["(not a mapping)"]
        if bad:
            raise ValueError(f"{where}: imitation.{key}: unknown reference setting(s) "
                             f"{', '.join(bad)}; allowed: {', '.join(sorted(allowed))}")
    weights = out["phase_weights"]
    if not isinstance(weights, dict):
        raise ValueError(f"{where}: imitation.phase_weights must map phases to weights, "
                         f"got {weights!r}")
    for name, weight in weights.items():
        if name not in PHASES:
            raise ValueError(f"{where}: imitation.phase_weights: unknown phase {name!r}; "
                             f"allowed: {', '.join(PHASES)}")
        if not isinstance(weight, (int, float)) or not 0.0 < weight <= 1000.0:
            raise ValueError(f"{where}: imitation.phase_weights.{name} must lie in "
                             f"(0, 1000], got {weight!r}")
    return out


def adapter_config(cfg: dict[str, Any], residual: bool) -> AdapterConfig:
    d = dict(cfg.get("adapter", {}))
    if residual:
        d.update(cfg.get("residual_adapter", {"residual": True}))
        d["residual"] = True
    return AdapterConfig.from_dict(d)


def algo_class(name: str) -> Any:
    """The algorithm class registered as ``name``."""
    import importlib

    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; choose one of {', '.join(ALGORITHMS)}")
    module, _, cls = ALGORITHMS[name].partition(":")
    return getattr(importlib.import_module(module), cls)


def small_cnn_extractor() -> Any:
    """The features extractor class for ``vision`` (built lazily: needs torch)."""
    import torch
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    class SmallCNNExtractor(BaseFeaturesExtractor):
        """A three-layer CNN on the grayscale image, concatenated with the state features.

        Sized for a 96 px image: 8x8/4, 4x4/2, 3x3/1 convolutions, then a linear layer to
        ``cnn_features``. Images arrive channel-first (SB3 transposes them), scaled to [0, 1].
        """

        def __init__(self, observation_space: gym.spaces.Dict,
                     cnn_channels: tuple[int, int, int] = (16, 32, 32),
                     cnn_features: int = 64) -> None:
            img = observation_space["image"]
            n_state = int(np.prod(observation_space["state"].shape))
            super().__init__(observation_space, features_dim=cnn_features + n_state)
            c1, c2, c3 = cnn_channels
            nn = torch.nn
            self.cnn = nn.Sequential(
                nn.Conv2d(img.shape[0], c1, 8, stride=4), nn.ReLU(),
                nn.Conv2d(c1, c2, 4, stride=2), nn.ReLU(),
                nn.Conv2d(c2, c3, 3, stride=1), nn.ReLU(), nn.Flatten())
            with torch.no_grad():
                n_flat = self.cnn(torch.zeros(1, *img.shape)).shape[1]
            self.head = nn.Sequential(nn.Linear(n_flat, cnn_features), nn.ReLU())

        def forward(self, observations: dict[str, Any]) -> Any:
            z = self.head(self.cnn(observations["image"]))
            return torch.cat([z, torch.flatten(observations["state"], 1)], dim=1)

    return SmallCNNExtractor


def policy_kwargs(cfg: dict[str, Any]) -> dict[str, Any]:
    import torch

    p = cfg.get("policy", {})
    kw: dict[str, Any] = {
        "net_arch": list(p.get("net_arch", [128, 128])),
        "activation_fn": {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU,
                          "elu": torch.nn.ELU}[p.get("activation", "tanh")],
    }
    if "log_std_init" in p:
        kw["log_std_init"] = float(p["log_std_init"])
    if cfg["observation"] == "vision":
        kw["features_extractor_class"] = small_cnn_extractor()
        kw["features_extractor_kwargs"] = {
            "cnn_channels": tuple(p.get("cnn_channels", (16, 32, 32))),
            "cnn_features": int(p.get("cnn_features", 64))}
    return kw


def pick_device(cfg: dict[str, Any], device: str) -> str:
    """``auto``: the GPU when present for SAC or a CNN (PPO with an MLP runs faster on the
    CPU, as SB3 documents); ``cpu`` / ``cuda`` as given."""
    if device != "auto":
        return device
    import torch

    if torch.cuda.is_available() and (cfg["algo"] == "sac" or cfg["observation"] == "vision"):
        return "cuda"
    return "cpu"


def make_model(cfg: dict[str, Any], venv: Any, seed: int, device: str = "auto",
               tensorboard_log: str | None = None) -> Any:
    algo = algo_class(cfg["algo"])
    hp = copy.deepcopy(cfg.get("hyperparameters", {}))
    policy: Any = "MultiInputPolicy" if cfg["observation"] == "vision" else "MlpPolicy"
    kw = policy_kwargs(cfg)
    adapter = AdapterConfig.from_dict(cfg.get("adapter", {}))
    if adapter.privileged_critic:
        if cfg["algo"] != "ppo":
            raise ValueError("adapter privileged_critic (an asymmetric actor-critic) is for "
                             f"ppo, not {cfg['algo']}")
        from .asymmetric import AsymmetricActorCriticPolicy

        policy, kw["actor_features"] = AsymmetricActorCriticPolicy, adapter.actor_size
    members = cfg.get("policy", {}).get("ensemble")
    if members is not None:
        if adapter.privileged_critic:
            raise ValueError("policy.ensemble and adapter privileged_critic do not combine")
        from .ensemble import EnsemblePolicy

        policy, kw["members"] = EnsemblePolicy, members
    try:
        return algo(policy, venv, seed=seed, device=pick_device(cfg, device),
                    tensorboard_log=tensorboard_log, policy_kwargs=kw, verbose=0, **hp)
    except TypeError as e:
        raise ValueError(f"bad hyperparameters for {cfg['algo']}: {e}") from None
