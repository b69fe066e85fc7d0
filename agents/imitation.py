"""Imitation of the reference pipeline: demonstrations, behaviour cloning and DAgger.

The student is an SB3 policy of the class PPO uses (:mod:`agents.factory`), fed by the same
:class:`~agents.adapter.Adapter` as every learned agent, so a cloned student is an ordinary
PPO checkpoint: ``aerial-recovery evaluate --policy`` scores it and ``--init-from`` starts a
fine-tuning run from it.

* :func:`rollout` flies one seeded episode. At each of the student's decisions (every
  ``action_repeat`` control steps) it records the student's features and the **label**: the
  reference's command at that step expressed as the agent's output (``(command - base) /
  action_scale``, clipped to [-1, 1]). By default not once the reference's land detector
  has fired (phase ``landed``): from then on it idles the motors whatever the child does;
  ``label_landed`` keeps those rows, so that a student learns to idle on the platform too.
* The expert is the reference in its **labelling mode** (:func:`baselines.reference.labeller`):
  the generator re-anchored on the child's actual state, so that its advice on a state the
  student visits is the advice for that state, not for a plan the child has left. It reads the
  same observations as the student (state machine, filter and timers follow them), never the
  simulator.
* :func:`fit` regresses the student's action mean on the labels (mean squared error), with
  the observation normalisation fixed from the first data set.
* :class:`Demonstrations` is a data set with its provenance (scenario, seeds, overrides,
  adapter, mixing), saved as ``.npz`` + ``.json`` so that a run can be repeated.

Everything random (the mixing draws) comes from a seeded :class:`numpy.random.Generator`.
"""

from __future__ import annotations

import json
import multiprocessing as mp
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

import aerial_recovery_env  # noqa: F401  (registers the environment)
from baselines.mission import PHASES
from baselines.reference import labeller

from .adapter import Adapter, AdapterConfig

DEMO_FORMAT = "aerial-recovery-demonstrations"


@dataclass
class Demonstrations:
    """Student observations and reference labels, one row per student decision."""

    obs: NDArray[np.float32]
    labels: NDArray[np.float32]
    episode: NDArray[np.int64]
    """Index into ``episodes`` of each row."""
    episodes: list[dict[str, Any]] = field(default_factory=list)
    """Per episode: scenario, seed, beta, round, outcome, success, steps."""
    meta: dict[str, Any] = field(default_factory=dict)
    images: NDArray[np.uint8] | None = None
    """The camera images (rows, H, W, C) of a ``vision`` student; None for ``state``."""
    phase: NDArray[np.int8] | None = None
    """The reference's mission phase at each row: an index into
    :data:`baselines.mission.PHASES` (-1: unknown, a set saved before phases were kept)."""

    def __post_init__(self) -> None:
        if self.phase is None:
            self.phase = np.full(len(self.labels), -1, np.int8)

    def __len__(self) -> int:
        return len(self.labels)

    @staticmethod
    def empty(n_obs: int, image_shape: tuple[int, ...] | None = None) -> Demonstrations:
        return Demonstrations(np.zeros((0, n_obs), np.float32), np.zeros((0, 4), np.float32),
                              np.zeros(0, np.int64), images=None if image_shape is None
                              else np.zeros((0, *image_shape), np.uint8))

    def extend(self, other: Demonstrations) -> None:
        if (self.images is None) != (other.images is None):
            raise ValueError("cannot join demonstrations with and without images")
        if self.images is not None:
            self.images = np.concatenate([self.images, other.images])
        self.obs = np.concatenate([self.obs, other.obs])
        self.labels = np.concatenate([self.labels, other.labels])
        self.phase = np.concatenate([self.phase, other.phase])
        self.episode = np.concatenate([self.episode, other.episode + len(self.episodes)])
        self.episodes += other.episodes

    def successful(self) -> Demonstrations:
        """The rows of the episodes that ended in success (episodes renumbered)."""
        return self.subset([i for i, e in enumerate(self.episodes) if e.get("success")])

    def demonstrations_only(self) -> Demonstrations:
        """The rows of the expert's own episodes (round 0), without DAgger's rounds."""
        return self.subset([i for i, e in enumerate(self.episodes) if not e.get("round")])

    def subset(self, keep: list[int]) -> Demonstrations:
        """The rows of episodes ``keep`` (indices into ``episodes``, renumbered)."""
        index = np.full(len(self.episodes), -1, np.int64)
        index[keep] = np.arange(len(keep))
        rows = np.isin(self.episode, keep)
        return Demonstrations(self.obs[rows], self.labels[rows], index[self.episode[rows]],
                              [self.episodes[i] for i in keep], dict(self.meta),
                              None if self.images is None else self.images[rows],
                              self.phase[rows])

    def save(self, path: str | Path) -> Path:
        """``path`` (.npz: the arrays) and ``path`` with .json (the provenance)."""
        path = Path(path).with_suffix(".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        extra = {} if self.images is None else {"images": self.images}
        np.savez_compressed(path, obs=self.obs, labels=self.labels, episode=self.episode,
                            phase=self.phase, **extra)
        path.with_suffix(".json").write_text(json.dumps(
            {"format": DEMO_FORMAT, "rows": len(self), "meta": self.meta,
             "episodes": self.episodes}, indent=1))
        return path

    @staticmethod
    def load(path: str | Path) -> Demonstrations:
        path = Path(path).with_suffix(".npz")
        try:
            head = json.loads(path.with_suffix(".json").read_text())
            arrays = np.load(path)
            d = Demonstrations(arrays["obs"], arrays["labels"], arrays["episode"],
                               head["episodes"], head["meta"],
                               arrays["images"] if "images" in arrays.files else None,
                               arrays["phase"] if "phase" in arrays.files else None)
        except (OSError, KeyError, ValueError, TypeError) as e:
            raise ValueError(f"{path}: not a demonstration set ({type(e).__name__}: {e})"
                             ) from None
        if head.get("format") != DEMO_FORMAT or len(d.obs) != len(d.labels):
            raise ValueError(f"{path}: not a demonstration set")
        return d


def label_of(adapter: Adapter, command: NDArray) -> NDArray[np.float64]:
    """The agent output that reproduces ``command`` through ``adapter`` (clipped to +-1)."""
    return np.clip((np.asarray(command, np.float64) - adapter.base) / adapter.scale, -1.0, 1.0)


def rollout(env: gym.Env, adapter: Adapter, expert: Any, seed: int, beta: float = 1.0,
            student: Any = None, rng: np.random.Generator | None = None,
            noise: float = 0.0, label_landed: bool = False
            ) -> tuple[list, list, list[int], dict[str, Any]]:
    """One episode (see the module's description); returns the features, labels and
    reference phases (indices into ``PHASES``) of every decision and the episode's record.
    ``student``: an :class:`~agents.checkpoint.SB3Policy` whose model acts on the adapter's
    features (None: the expert flies throughout). ``noise``: the standard deviation, in
    units of the agent's output, of a perturbation added to each of the expert's decisions
    before it flies (held over the decision's control steps, clipped to the output's +-1);
    the label stays the expert's clean advice, so the data set shows how the expert recovers
    from the small errors a student will make (noise injection, "DART": Laskey et al., 2017).
    ``label_landed``: keep the rows after the land detector has fired (the advice to idle)."""
    if adapter.config.residual:
        raise ValueError("imitation trains a stand-alone student, not a residual agent")
    if (student is not None or noise > 0.0) and rng is None:
        raise ValueError("rollout with a student or noise needs rng for its draws")
    obs, _ = env.reset(seed=seed)
    adapter.reset()
    expert.reset()
    feats_out, labels_out, phases_out = [], [], []
    repeat = adapter.config.action_repeat
    k, expert_flies, info = 0, True, {}
    while True:
        feats = adapter.observe(obs)
        command = expert.predict(obs, episode_start=[k == 0])[0]
        if k % repeat == 0:
            label = label_of(adapter, command)
            phase = expert.diagnostics().phase
            if phase != "landed" or label_landed:
                feats_out.append(feats)
                labels_out.append(label)
                phases_out.append(PHASES.index(phase))
            expert_flies = student is None or rng.random() < beta
            if expert_flies and noise > 0.0:
                expert_flies = False  # the perturbed advice flies, held like a student's
                action = adapter.action(np.clip(label + noise * rng.standard_normal(4),
                                                -1.0, 1.0))
            elif expert_flies:
                adapter.held = label
                action = command
            else:
                mine, _ = student.model.predict(student.normalise(feats), deterministic=True)
                action = adapter.action(mine)
        else:
            action = command if expert_flies else adapter.action(None, decide=False)
        obs, _, term, trunc, info = env.step(action)
        k += 1
        if term or trunc:
            break
    record = {"seed": int(seed), "beta": float(beta), "steps": k, "rows": len(labels_out),
              "outcome": str(info.get("outcome", "timeout")),
              "success": bool(info.get("is_success", False))}
    return feats_out, labels_out, phases_out, record


@dataclass(frozen=True)
class CollectJob:
    """What one worker flies: ``scenario`` episodes on ``seeds``."""

    scenario: str
    observation: str
    overrides: dict[str, Any]
    adapter: dict[str, Any]
    seeds: tuple[int, ...]
    beta: float = 1.0
    student: str | None = None
    """Checkpoint of the student (None: demonstrations only)."""
    rng_seed: int = 0
    labeller: dict[str, Any] = field(default_factory=dict)
    """Settings of the labelling reference (:class:`~baselines.settings.PolicyConfig`
    fields, over :func:`~baselines.reference.labeller`'s)."""
    noise: float = 0.0
    """Perturbation of the expert's decisions (:func:`rollout`)."""
    label_landed: bool = False
    """Keep the rows after the land detector has fired (:func:`rollout`)."""


def _collect(job: CollectJob) -> tuple[list, list, list, list[dict]]:
    from .checkpoint import load_policy

    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass
    env = gym.make("AerialRecovery-v0", scenario=job.scenario, observation=job.observation,
                   **job.overrides)
    try:
        student = None if job.student is None else load_policy(job.student, env)
        adapter = student.adapter if student is not None else Adapter(
            AdapterConfig.from_dict(job.adapter), env)
        expert = labeller(env, **job.labeller)
        obs, labels, phases, records = [], [], [], []
        for i, seed in enumerate(job.seeds):
            rng = np.random.default_rng([job.rng_seed, seed])
            f, lab, ph, rec = rollout(env, adapter, expert, seed, job.beta, student, rng,
                                      job.noise, job.label_landed)
            obs += f
            labels += lab
            phases += ph
            records.append({**rec, "scenario": job.scenario, "index": i})
        return obs, labels, phases, records
    finally:
        env.close()


def collect(jobs_list: list[CollectJob], processes: int = 1) -> Demonstrations:
    """Run the jobs (in ``processes`` worker processes when > 1) and gather their rows in
    the jobs' order (so the data set does not depend on ``processes``)."""
    if processes > 1 and len(jobs_list) > 1:
        with mp.get_context("spawn").Pool(min(processes, len(jobs_list))) as pool:
            parts = pool.map(_collect, jobs_list)
    else:
        parts = [_collect(j) for j in jobs_list]
    out: Demonstrations | None = None
    for obs, labels, phases, records in parts:
        if not obs:
            continue
        images = None
        if isinstance(obs[0], dict):
            images = np.stack([o["image"] for o in obs]).astype(np.uint8)
            obs = [o["state"] for o in obs]
        arr = np.asarray(obs, np.float32)
        ep = np.repeat(np.arange(len(records)), [r["rows"] for r in records])
        part = Demonstrations(arr, np.asarray(labels, np.float32), ep, records, images=images,
                              phase=np.asarray(phases, np.int8))
        if out is None:
            out = Demonstrations.empty(arr.shape[1],
                                       None if images is None else images.shape[1:])
        out.extend(part)
    if out is None:
        raise ValueError("collect: no episodes were flown")
    return out


def actor_parameters(policy: Any) -> list[Any]:
    """The parameters of an SB3 actor-critic policy's actor: everything but the value head
    and the critic's own layers."""
    return [p for n, p in policy.named_parameters()
            if not n.startswith(("value_net", "mlp_extractor.value_net", "vf_features"))]


def fit(policy: Any, obs_mean: NDArray, obs_std: NDArray, data: Demonstrations, epochs: int,
        batch_size: int = 256, learning_rate: float = 1e-3, seed: int = 0,
        clip: float = 10.0, phase_weights: dict[str, float] | None = None) -> list[float]:
    """Regress ``policy``'s (an SB3 ``ActorCriticPolicy``) action mean on the labels by mean
    squared error on observations normalised with ``obs_mean`` / ``obs_std``, each action
    axis's error in units of its labels' standard deviation (the yaw command varies a tenth
    as much as the thrust); returns each epoch's mean loss. ``phase_weights``: a weight per
    reference phase (``PHASES``; unnamed phases weigh 1), the rows' weights scaled to a
    mean of 1, so that the few seconds of a landing count as much as the long approach."""
    import torch

    gen = torch.Generator().manual_seed(seed)
    x = torch.as_tensor(np.clip((data.obs - obs_mean) / obs_std, -clip, clip),
                        dtype=torch.float32)
    # images channel-first as uint8 (SB3's policy scales them to [0, 1] itself)
    img = (None if data.images is None
           else torch.as_tensor(np.ascontiguousarray(np.moveaxis(data.images, -1, 1))))
    y = torch.as_tensor(data.labels, dtype=torch.float32)
    w = 1.0 / (y.std(dim=0) + 1e-3) ** 2
    rw = np.ones(len(data), np.float32)
    for name, weight in (phase_weights or {}).items():
        rw[data.phase == PHASES.index(name)] = weight
    rw_t = torch.as_tensor(rw / rw.mean())[:, None]
    opt = torch.optim.Adam(actor_parameters(policy), lr=learning_rate)
    policy.set_training_mode(True)
    losses = []
    for _ in range(epochs):
        order = torch.randperm(len(x), generator=gen)
        total = 0.0
        for i in range(0, len(x), batch_size):
            idx = order[i:i + batch_size]
            batch = x[idx] if img is None else {"state": x[idx], "image": img[idx].float()}
            mean = policy.get_distribution(batch).distribution.mean
            loss = torch.mean(rw_t[idx] * w * (mean - y[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        losses.append(total / len(x))
    policy.set_training_mode(False)
    return losses
