"""The training loop behind ``mrta train NAME`` (PPO, stable-baselines3).

``NAME`` is any registered learned model (:mod:`mrta.rl.learned`: CapAM, BiG-CAM or a third
party's); the model says which network and SB3 policy to train, its action kind and its
warm-start loss, and this loop knows nothing else of it.

A run writes into its output folder, a layout meant to be committed to git (small files, one
of each, replaced rather than accumulated: ``training/<run>/``, docs/training.md)::

    config.json              the run's options (the effective rollout size included)
    curve.csv                one row per PPO update: steps, episodes, mean completion, losses, speed
    state.pt                 the latest resumable checkpoint (weights, optimizer, counters, RNG,
                             env states), replaced at every save
    model.pt                 the latest model alone (what plugins and ``mrta run`` load)
    checkpoints/step-N.pt    the model alone at each of the paper's milestones reached
    .gitattributes           ``*.pt binary``

``state.pt`` (and ``model.pt``) are replaced at the first update boundary at or after each
milestone (the paper's 50K, 100K, 500K, 1M, 2M, 3M, 5M steps), every ``checkpoint_every`` steps,
every ``save_minutes`` minutes of training and at the end; the milestone files are weights only
(~2 MB each, 7 at most). With the paper's rollout of 50 000 steps the milestones fall exactly on
update boundaries.

Envs: ``vec="batched"`` (:class:`mrta.rl.vecenv.BatchedEnv`, the default) steps every episode in
one process and writes the observations in place; ``"dummy"`` and ``"subproc"`` are SB3's
VecEnvs of :class:`mrta.rl.envs.TrainingEnv` (the same observations, slower). ``mix`` trains on
a mixture of sizes and variants (:mod:`mrta.rl.mix`); ``observation`` is ``"v1"`` (scale-free,
docs/env.md) for the built-in models unless asked otherwise.

``resume`` continues a run exactly: the weights, the optimizer, the step and update counters,
the RNG streams (torch, numpy, python) and every env's episode in progress are restored as they
were at the boundary, so N steps then a resume to M steps gives the same weights and curve as M
steps in one go. Ctrl-C saves the state of the last completed update (the weights do not change
while a rollout is collected; an interrupted update is redone) and says where. ``state.pt`` is
written atomically; when it is unreadable anyway (a copy cut short), resume says so and falls
back to a resumable ``checkpoints/step-N.pt`` of a run written before this layout, if any.

Every size read from a file (``config.json``, a checkpoint's hyperparameters) is checked
before anything is allocated: the rollout buffer, the envs and the expert data must fit in the
memory available (:meth:`TrainConfig.memory_bytes`), and a checkpoint's network must be exactly
the one its weights fill (:func:`mrta.rl.checkpoint.check_weights_fit`).
"""

from __future__ import annotations

import contextlib
import csv
import importlib.metadata
import io
import json
import math
import platform
import random
import re
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, fields
from datetime import UTC, datetime
from functools import partial
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

from mrta.allocator import Allocator
from mrta.features import OBSERVATIONS, UNITS, feature_sizes
from mrta.files import atomic_write, read_json, write_json
from mrta.memory import HEADROOM, available_bytes, episode_bytes
from mrta.rl.checkpoint import (
    Checkpoint,
    check_weights_fit,
    load_checkpoint,
    network_skeleton,
    save_checkpoint,
)
from mrta.rl.envs import TrainingEnv
from mrta.rl.learned import LearnedModel, learned_model
from mrta.rl.mix import PRESETS, ScenarioMix, preset
from mrta.rl.policies import PRECISIONS, NetworkPolicy
from mrta.rl.ppo import MicroBatchPPO
from mrta.rl.vecenv import BatchedEnv

#: The paper's checkpoint steps (Sinkhorn distances at these steps: docs/evaluation.md).
MILESTONES = (50_000, 100_000, 500_000, 1_000_000, 2_000_000, 3_000_000, 5_000_000)
CURVE_FIELDS = (
    "timesteps",
    "updates",
    "episodes",
    "completion_mean",
    "completion_std",
    "episode_length_mean",
    "policy_loss",
    "value_loss",
    "entropy_loss",
    "approx_kl",
    "clip_fraction",
    "explained_variance",
    "steps_per_s",
    "update_s",
    "wall_s",
)
#: Checkpoint file name of a step count (the milestones' weights, in ``checkpoints/``).
CHECKPOINT_NAME = "step-{:010d}.pt"
#: The run folder's resumable checkpoint (replaced at every save).
STATE_NAME = "state.pt"
#: The run folder's .gitattributes: checkpoints are binary for git.
GITATTRIBUTES = "*.pt binary\n"
#: The vectorised envs (``vec``).
VECS = ("batched", "dummy", "subproc")
#: Who plays the warm start's episodes: the teacher, or the init_from model (DAgger).
EXPERT_PLAYERS = ("teacher", "self")
#: Most vectorised envs of a run.
MAX_ENVS = 256
#: Largest scenario side of a training run (tasks, robots): the scenario reader's own limit.
MAX_SIZE = 1_000_000


@dataclass
class TrainConfig:
    """Every option of a training run (defaults: the paper's settings, docs/evaluation.md).

    ``model`` is a registered learned model's name; ``arch`` its hyperparameters (empty: its
    network's own defaults); ``exploration``, ``epsilon``, ``greedy`` and ``log_prob`` reach
    the SB3 policy of a model that takes them (``LearnedModel.policy_options``: BiG-CAM's).
    ``n_steps`` is the rollout buffer (env steps per PPO update, all envs together, the
    paper's 50 000); ``batch_size`` the PPO minibatch (10 000); ``micro_batch`` the states per
    backward pass (memory only: the gradient is the minibatch's). A run shorter than one
    rollout uses a rollout of the whole run. ``epochs``, ``lr``, ``gamma`` ... are not given in
    the paper: see docs/learned.md for the choices.

    ``observation``: ``"v0"`` or ``"v1"`` (docs/env.md); None: v1 for a network that takes
    its feature widths (``task_features``, ``robot_features``: CapAM, BiG-CAM), else what the
    network reads (filled in by :meth:`resolve`). ``units``: how a v0 observation reads a
    scenario's numbers, as the learned plugins' option: ``"paper"`` (default, as every shipped
    model was trained) or ``"scenario"`` (mapped into the paper's scales first,
    :func:`mrta.features.units_v0`; a network so trained plays with ``units="scenario"`` by
    default, ``vec="batched"`` only). ``mix``: a preset name (``sizes``,
    ``variants``, ``all``) or a :meth:`mrta.rl.mix.ScenarioMix.to_dict` mapping, replacing
    ``tasks``, ``robots`` and ``generator``; ``curriculum_steps`` ramps its sizes in.
    ``device``: where PPO and the warm start compute (:func:`training_device`: ``"cpu"``, the
    default, ``"cuda"`` or ``"auto"``); the envs, the teacher and the files stay on the CPU.
    ``precision``: ``"bf16"`` runs the networks' matrix products in bfloat16 (autocast);
    ``compact``: the networks compute on the live nodes only. ``save_minutes``: replace
    ``state.pt`` at least this often (0: only at the milestones, ``checkpoint_every`` and the
    end). ``init_from``: a checkpoint whose weights PPO starts from (fine-tuning: a file, a run
    folder's ``model.pt`` or a shipped model's name such as ``"default"``); its architecture
    and observation become the run's (:func:`init_checkpoint`), the optimizer starts fresh.
    ``expert_player``: who plays the warm start's episodes, ``"teacher"`` (default) or
    ``"self"``: the ``init_from`` model plays and the teacher labels the states it visits
    (one round of DAgger, :func:`mrta.rl.expert.collect_expert_states`).
    """

    model: str
    out: str
    tasks: int = 50
    robots: int = 6
    generator: dict[str, Any] = field(default_factory=dict)
    steps: int = 5_000_000
    seed: int = 0
    n_envs: int = 1
    vec: str = "batched"
    n_steps: int = 50_000
    batch_size: int = 10_000
    micro_batch: int = 1_000
    epochs: int = 10
    lr: float = 1e-4
    gamma: float = 1.0
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float | None = None
    arch: dict[str, Any] = field(default_factory=dict)
    exploration: str = "sample"
    epsilon: float = 0.2
    greedy: str = "mean"
    log_prob: str = "sum"
    checkpoint_every: int = 0
    milestones: tuple[int, ...] = MILESTONES
    init_from: str | None = None
    init_from_expert: bool = False
    expert_episodes: int = 100
    expert_epochs: int = 20
    expert_lr: float = 1e-3
    expert_fit: str = "all"
    expert_targets: str = "actions"
    expert_player: str = "teacher"
    teacher: str = "bigmrta"
    teacher_options: dict[str, Any] = field(default_factory=dict)
    threads: int = 0
    observation: str | None = None
    units: str = "paper"
    mix: Any = None
    curriculum_steps: int = 0
    precision: str = "fp32"
    compact: bool = True
    save_minutes: float = 10.0
    device: str = "cpu"
    # Filled in by the run: the rollout per env and minibatch actually used.
    rollout_per_env: int = 0
    effective_batch: int = 0

    def validate(self) -> None:
        """ValueError naming the first bad option (sizes first, then memory)."""
        learned = self.learned()
        for name in (
            "tasks",
            "robots",
            "steps",
            "n_envs",
            "n_steps",
            "batch_size",
            "micro_batch",
            "epochs",
            "expert_episodes",
            "expert_epochs",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}: {value!r} must be an integer >= 1")
        for name in ("checkpoint_every", "threads", "seed", "curriculum_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name}: {value!r} must be an integer >= 0")
        for name, low, high in (
            ("lr", 0, math.inf),
            ("gamma", 0, 1),
            ("gae_lambda", 0, 1),
            ("clip_range", 0, math.inf),
            ("vf_coef", 0, math.inf),
            ("max_grad_norm", 0, math.inf),
            ("expert_lr", 0, math.inf),
        ):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not (low < value <= high):
                raise ValueError(f"{name}: {value!r} must be a number in ({low}, {high}]")
        if not isinstance(self.ent_coef, (int, float)) or not 0 <= self.ent_coef < math.inf:
            raise ValueError(f"ent_coef: {self.ent_coef!r} must be a number >= 0")
        if not 0 <= self.epsilon <= 1:
            raise ValueError(f"epsilon: {self.epsilon!r} must be in [0, 1]")
        if self.exploration not in ("sample", "epsilon", "decider"):
            raise ValueError(
                f"exploration: {self.exploration!r} must be 'sample', 'epsilon' or 'decider'"
            )
        if self.greedy not in ("mean", "median"):
            raise ValueError(f"greedy: {self.greedy!r} must be 'mean' or 'median'")
        if self.log_prob not in ("sum", "mean"):
            raise ValueError(f"log_prob: {self.log_prob!r} must be 'sum' or 'mean'")
        if self.expert_fit not in ("all", "value"):
            raise ValueError(f"expert_fit: {self.expert_fit!r} must be 'all' or 'value'")
        if self.expert_targets not in ("actions", "soft"):
            raise ValueError(f"expert_targets: {self.expert_targets!r} must be 'actions' or 'soft'")
        if not isinstance(self.teacher_options, dict):
            raise ValueError(f"teacher_options: {self.teacher_options!r} must be a dict")
        if self.expert_player not in EXPERT_PLAYERS:
            raise ValueError(
                f"expert_player: {self.expert_player!r} must be one of {', '.join(EXPERT_PLAYERS)}"
            )
        if self.expert_player == "self" and not (self.init_from_expert and self.init_from):
            raise ValueError(
                "expert_player: 'self' plays the --init-from model in the warm start's "
                "episodes (DAgger); it needs --init-from and --init-from-expert"
            )
        if self.init_from_expert:
            teacher = self.teacher_allocator()  # ValueError naming a bad teacher or option
            policy = getattr(teacher, "policy", None)
            if self.expert_targets == "soft" and not hasattr(policy, "log_probs"):
                raise ValueError(
                    "expert_targets: 'soft' fits a learned teacher's action probabilities; "
                    f"{'BiG-MRTA' if teacher is None else repr(teacher)} gives none (give "
                    "a learned --teacher, e.g. capam)"
                )
        if self.init_from is not None:
            if not isinstance(self.init_from, str) or not self.init_from:
                raise ValueError(f"init_from: {self.init_from!r} must be a checkpoint's path")
            if self.init_from_expert and not self.has_teacher:
                raise ValueError(
                    "init_from: starts from a trained model's weights; init_from_expert "
                    "would fit them again on BiG-MRTA (give one of the two, or a teacher "
                    "to distil into them)"
                )
        if self.vec not in VECS:
            raise ValueError(f"vec: {self.vec!r} must be one of {', '.join(VECS)}")
        if self.precision not in PRECISIONS:
            raise ValueError(
                f"precision: {self.precision!r} must be one of {', '.join(PRECISIONS)}"
            )
        if not isinstance(self.compact, bool):
            raise ValueError(f"compact: {self.compact!r} must be true or false")
        training_device(self.device)  # ValueError naming a bad or absent device
        if (
            isinstance(self.save_minutes, bool)
            or not isinstance(self.save_minutes, (int, float))
            or not 0 <= self.save_minutes < math.inf
        ):
            raise ValueError(f"save_minutes: {self.save_minutes!r} must be a number >= 0")
        if self.observation is not None and self.observation not in OBSERVATIONS:
            raise ValueError(
                f"observation: {self.observation!r} must be one of {', '.join(OBSERVATIONS)}"
            )
        if self.units not in UNITS:
            raise ValueError(f"units: {self.units!r} must be one of {', '.join(UNITS)}")
        mix = self.scenario_mix()  # ValueError naming a bad mix
        if mix is not None and mix.curriculum_steps and self.vec == "subproc":
            raise ValueError("curriculum_steps: needs --vec batched or dummy (not subproc)")
        if self.target_kl is not None and not self.target_kl > 0:
            raise ValueError(f"target_kl: {self.target_kl!r} must be > 0")
        for name, high in (("tasks", MAX_SIZE), ("robots", MAX_SIZE), ("n_envs", MAX_ENVS)):
            if getattr(self, name) > high:
                raise ValueError(f"{name}: {getattr(self, name)} must be at most {high}")
        if not isinstance(self.arch, dict) or not all(isinstance(k, str) for k in self.arch):
            raise ValueError(f"arch: {self.arch!r} must be a dict of hyperparameters")
        if not isinstance(self.generator, dict):
            raise ValueError(f"generator: {self.generator!r} must be a dict of options")
        reads, _ = resolve_observation(learned, self.arch, self.observation, self.model)
        if self.units != "paper" and (reads != "v0" or self.vec != "batched"):
            raise ValueError(
                f"units: {self.units!r} maps a v0 observation in the batched envs; this run "
                f"reads observation {reads} with vec {self.vec!r} (v1 is scale-free already)"
            )
        if self.init_from_expert and learned.imitation is None:
            raise ValueError(
                f"init_from_expert: model {self.model!r} has no warm start (its "
                "LearnedModel gives no imitation loss)"
            )
        need, have = self.memory_bytes(learned), available_bytes()
        if need > HEADROOM * have:
            raise ValueError(
                f"memory: a run of {self.tasks} tasks x {self.robots} robots with a rollout of "
                f"{min(self.n_steps, self.steps)} steps and {self.n_envs} envs needs about "
                f"{need / 2**30:.1f} GiB (rollout buffer, envs, expert data), but only "
                f"{have / 2**30:.1f} GiB is available: refused before starting (lower "
                "--n-steps, --n-envs, --expert-episodes or the scenario size)"
            )

    @property
    def has_teacher(self) -> bool:
        """Whether the warm start plays another allocator than BiG-MRTA, the expert."""
        return not (self.teacher == "bigmrta" and not self.teacher_options)

    def player_allocator(self) -> Allocator | None:
        """The allocator that plays the warm start's episodes when it is not the teacher
        (``expert_player="self"``: the ``init_from`` model, greedy; None: the teacher plays).
        torch's CPU threads are left as they were (see :meth:`teacher_allocator`)."""
        if self.expert_player == "teacher" or self.init_from is None:
            return None
        return _allocator_keeping_threads(self.model, checkpoint=self.init_from)

    def teacher_allocator(self) -> Allocator | None:
        """The allocator whose decisions the warm start fits (None: BiG-MRTA, the expert).

        torch's CPU threads are left as they were: a learned teacher's plugin sets its own
        (the learned plugins' ``threads=1``), which would otherwise hold for the whole run."""
        if not self.has_teacher:
            return None
        try:
            return _allocator_keeping_threads(self.teacher, **self.teacher_options)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"teacher: {exc}") from None

    def learned(self) -> LearnedModel:
        """The registered learned model of ``model`` (ValueError naming what is installed)."""
        return learned_model(self.model)

    def memory_bytes(self, learned: LearnedModel | None = None) -> int:
        """Estimated bytes of the run's rollout buffer (held twice while an update shuffles
        it), its envs' episodes and, with ``init_from_expert``, the expert's decision states
        (about N_T + N_R per episode, each cut to its scenario's size: on a mix, the mix's
        weighted mean of that per episode). The network and its activations are not
        included."""
        learned = learned or self.learned()
        t, r = self.sizes()
        # The training observation in the buffer (SB3 keeps each key's dtype): float32
        # features, int8 masks (v0: 4 + 5 features and the depot; v1: 5 + 8).
        n_tf, n_rf = feature_sizes(self.observation or "v1")

        def observation_bytes(n_t: int, n_r: int) -> int:
            return 4 * (n_tf * n_t + n_rf * n_r + 4) + (n_t + n_r + n_r * n_t + 1 + n_t) + 8

        observation = observation_bytes(t, r)
        action = 4 * r * t if learned.action == "bigraph" else 4
        step = observation + action + 4 * 6  # reward, return, value, log-prob, advantage, start
        rollout = 2 * min(self.n_steps, self.steps) * step
        envs = self.n_envs * (episode_bytes(t, r) + 2 * observation)
        expert = 0.0
        if self.init_from_expert:
            mix = self.scenario_mix()
            shares = (
                [(e.n_tasks, e.n_robots, w) for e, w in zip(mix.entries, mix.weights, strict=True)]
                if mix is not None
                else [(t, r, 1.0)]
            )
            total = sum(w for _, _, w in shares)
            for n_t, n_r, w in shares:
                states = self.expert_episodes * (n_t + n_r) * w / total
                expert += 2 * states * (observation_bytes(n_t, n_r) + 4 * n_r * n_t + 8 * n_r)
        return int(rollout + envs + expert)

    def sizes(self) -> tuple[int, int]:
        """The padded (tasks, robots) of the run: the mix's largest, or ``tasks``, ``robots``."""
        mix = self.scenario_mix()
        return (mix.max_tasks, mix.max_robots) if mix is not None else (self.tasks, self.robots)

    def scenario_mix(self) -> ScenarioMix | None:
        """The :class:`~mrta.rl.mix.ScenarioMix` of ``mix`` (None without one)."""
        if self.mix is None:
            return None
        if isinstance(self.mix, str):
            if self.mix not in PRESETS:
                raise ValueError(
                    f"mix: {self.mix!r} is not one of {', '.join(PRESETS)} (or a mix object)"
                )
            return preset(self.mix, self.curriculum_steps)
        mix = ScenarioMix.from_dict(self.mix)
        if self.curriculum_steps:
            mix = ScenarioMix(mix.entries, self.curriculum_steps)
        return mix

    def resolve(self) -> None:
        """Fill in the observation (and the network's feature widths in ``arch``) and spell
        a preset mix out, so that ``config.json`` describes the run completely."""
        observation, arch = resolve_observation(
            self.learned(), self.arch, self.observation, self.model
        )
        self.observation, self.arch = observation, arch
        mix = self.scenario_mix()
        if mix is not None:
            self.mix = {"entries": mix.to_dict()["entries"]}

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["milestones"] = list(self.milestones)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"config: unknown options {unknown}")
        data = dict(data)
        data["milestones"] = tuple(data.get("milestones", MILESTONES))
        # A run written before observation v1 and the batched envs read v0, in SB3's envs.
        data.setdefault("observation", "v0")
        data.setdefault("vec", "dummy")
        return cls(**data)


def training_device(name: Any) -> torch.device:
    """The torch device a run trains on: ``"cpu"``, ``"cuda"`` (or ``"cuda:N"``), or
    ``"auto"`` (the GPU where torch sees one, else the CPU); a ValueError naming ``device``
    for anything else or for a GPU this torch cannot use (a CPU build, no GPU)."""
    if not isinstance(name, str) or not re.fullmatch(r"cpu|auto|cuda(:\d+)?", name):
        raise ValueError(f"device: {name!r} must be 'cpu', 'cuda', 'cuda:N' or 'auto'")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(
                f"device: {name!r}, but torch {torch.__version__} sees no GPU here (a CPU "
                "build of torch, or no GPU); train with --device cpu or auto"
            )
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ValueError(
                f"device: {name!r}, but torch sees {torch.cuda.device_count()} GPU(s) here"
            )
    return device


def _allocator_keeping_threads(name: str, **options: Any) -> Allocator:
    """``Allocator(name, check=False, **options)`` with torch's CPU threads left as they were
    (a learned plugin sets its own, ``threads=1``, which would otherwise hold for the run)."""
    threads = torch.get_num_threads()
    try:
        return Allocator(name, check=False, **options)
    finally:
        torch.set_num_threads(threads)


def accepts_feature_widths(network: Any) -> bool:
    """Whether ``network(**arch)`` takes ``task_features`` and ``robot_features``."""
    import inspect

    try:
        parameters = inspect.signature(network).parameters
    except (TypeError, ValueError):
        return False
    return "task_features" in parameters and "robot_features" in parameters


def resolve_observation(
    learned: LearnedModel, arch: dict[str, Any], observation: str | None, model: str
) -> tuple[str, dict[str, Any]]:
    """(the observation a run trains on, the network's hyperparameters for it).

    A network that takes its feature widths gets those of ``observation`` (default v1); any
    other reads what it reads (its ``observation`` attribute, v0 without one), and asking it
    for another is a ValueError. The network is built on torch's meta device to check.
    """
    arch = dict(arch)
    if accepts_feature_widths(learned.network):
        requested = observation or "v1"
        n_tf, n_rf = feature_sizes(requested)
        arch.setdefault("task_features", n_tf)
        arch.setdefault("robot_features", n_rf)
    skeleton = network_skeleton(learned.network, arch, "arch", model)  # fits, in size too
    reads = getattr(skeleton, "observation", "v0")
    if observation is not None and reads != observation:
        raise ValueError(
            f"observation: model {model!r} with architecture {arch} reads observation "
            f"{reads!r}, not {observation!r}"
        )
    return reads, arch


@dataclass
class TrainResult:
    """What a run produced."""

    out: Path
    steps: int
    model_path: Path
    curve_path: Path
    checkpoints: list[Path]
    warm_start: dict[str, Any] | None
    interrupted: bool = False


# ---- vectorised envs -------------------------------------------------------------------------
def make_vec_env(config: TrainConfig) -> VecEnv:
    """The ``n_envs`` training envs: :class:`~mrta.rl.vecenv.BatchedEnv` (``vec="batched"``),
    or SB3's DummyVecEnv / SubprocVecEnv of :class:`~mrta.rl.envs.TrainingEnv`."""
    if config.observation is None:
        config.resolve()
    action = config.learned().action
    observation = config.observation or "v1"
    mix = config.scenario_mix()
    if config.vec == "batched":
        return BatchedEnv(
            config.n_envs,
            config.tasks,
            config.robots,
            action=action,
            generator=dict(config.generator),
            observation=observation,
            mix=mix,
            units=config.units,
        )
    factory = partial(
        TrainingEnv,
        config.tasks,
        config.robots,
        action=action,
        generator=dict(config.generator),
        observation=observation,
        mix=mix,
    )
    fns: list[Callable[[], gym.Env]] = [factory] * config.n_envs
    return SubprocVecEnv(fns) if config.vec == "subproc" else DummyVecEnv(fns)


def env_mix(env: VecEnv) -> ScenarioMix | None:
    """The scenario mix the envs draw from, in this process (None: none, or subprocesses)."""
    if isinstance(env, BatchedEnv):
        return env.mix
    if isinstance(env, DummyVecEnv):
        inner = getattr(env.envs[0], "env", None)
        return getattr(inner, "sampler", None)
    return None


def env_states(env: VecEnv) -> list[dict[str, Any]]:
    """Every env's episode in progress, JSON-ready (for a checkpoint)."""
    if isinstance(env, BatchedEnv):
        return env.resume_states()
    return env.env_method("resume_state")


def restore_env_states(env: VecEnv, states: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Rebuild the episodes of :func:`env_states`; returns the batch of observations."""
    if isinstance(env, BatchedEnv):
        return {k: v.copy() for k, v in env.restore_states(states).items()}
    observations = [env.env_method("restore", s, indices=[i])[0] for i, s in enumerate(states)]
    return _stack_observations(env, observations)


def _stack_observations(
    env: VecEnv, observations: list[dict[str, np.ndarray]]
) -> dict[str, np.ndarray]:
    space = cast(spaces.Dict, env.observation_space)
    out = {}
    for k, sub in space.spaces.items():
        shape = sub.shape or ()
        out[k] = (
            np.stack([o[k] for o in observations])
            .astype(sub.dtype)
            .reshape((len(observations), *shape))
        )
    return out


def build_model(config: TrainConfig, env: VecEnv) -> MicroBatchPPO:
    """The PPO model of ``config`` on ``env`` (seeded with ``config.seed``)."""
    if config.observation is None:
        config.resolve()
    learned = config.learned()
    policy_kwargs: dict[str, Any] = {"arch": dict(config.arch)}
    if issubclass(learned.policy, NetworkPolicy):
        policy_kwargs.update(precision=config.precision, compact=config.compact)
    known = {f.name for f in fields(TrainConfig)}
    for option in learned.policy_options:
        if option not in known:
            raise ValueError(
                f"model {config.model!r}: policy option {option!r} is not a training option "
                f"({', '.join(sorted(known))})"
            )
        policy_kwargs[option] = getattr(config, option)
    return MicroBatchPPO(
        learned.policy,
        env,
        n_steps=config.rollout_per_env,
        batch_size=config.effective_batch,
        n_epochs=config.epochs,
        learning_rate=config.lr,
        gamma=config.gamma,
        gae_lambda=config.gae_lambda,
        clip_range=config.clip_range,
        ent_coef=config.ent_coef,
        vf_coef=config.vf_coef,
        max_grad_norm=config.max_grad_norm,
        target_kl=config.target_kl,
        seed=config.seed,
        device=training_device(config.device),
        verbose=0,
        policy_kwargs=policy_kwargs,
        micro_batch_size=config.micro_batch,
    )


# ---- optimizer and RNG state as tensors + JSON -----------------------------------------------
def _optimizer_state(
    optimizer: torch.optim.Optimizer,
) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    sd = optimizer.state_dict()
    tensors, scalars = {}, {}
    for index, values in sd["state"].items():
        for key, value in values.items():
            if isinstance(value, torch.Tensor):
                tensors[f"optimizer.state.{index}.{key}"] = value
            else:
                scalars[f"{index}.{key}"] = value
    groups = json.loads(json.dumps(sd["param_groups"]))
    return tensors, {"param_groups": groups, "scalars": scalars}


def _load_optimizer(
    optimizer: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], saved: dict[str, Any]
) -> None:
    state: dict[int, dict[str, Any]] = {}
    try:
        for name, tensor in tensors.items():
            if name.startswith("optimizer.state."):
                index, key = name[len("optimizer.state.") :].split(".", 1)
                state.setdefault(int(index), {})[key] = tensor
        for name, value in saved["scalars"].items():
            index, key = name.split(".", 1)
            state.setdefault(int(index), {})[key] = value
        groups = saved["param_groups"]
        for group in groups:
            if isinstance(group.get("betas"), list):
                group["betas"] = tuple(group["betas"])
        optimizer.load_state_dict({"state": state, "param_groups": groups})
    except (ValueError, KeyError, TypeError, AttributeError, RuntimeError) as exc:
        raise ValueError(f"checkpoint: optimizer state does not fit ({exc})") from None


def _rng_state() -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    kind, keys, pos, has_gauss, cached = np.random.get_state()  # noqa: NPY002 - saving the global RNG a library may use
    py = random.getstate()
    tensors = {
        "rng.torch": torch.get_rng_state(),
        "rng.numpy_keys": torch.from_numpy(np.asarray(keys, dtype=np.int64)),
    }
    return tensors, {
        "numpy": {
            "kind": kind,
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached_gaussian": float(cached),
        },
        "python": [py[0], list(py[1]), py[2]],
    }


def _set_rng_state(tensors: dict[str, torch.Tensor], saved: dict[str, Any]) -> None:
    torch.set_rng_state(tensors["rng.torch"])
    n = saved["numpy"]
    np.random.set_state(  # noqa: NPY002 - restoring the global RNG
        (
            n["kind"],
            tensors["rng.numpy_keys"].numpy().astype(np.uint32),
            n["pos"],
            n["has_gauss"],
            n["cached_gaussian"],
        )
    )
    py = saved["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))


def _mrta_version() -> str:
    """mrta's version, from the installed metadata (the one place it lives)."""
    try:
        return importlib.metadata.version("mrta")
    except importlib.metadata.PackageNotFoundError:
        return "0+unknown"


def versions() -> dict[str, str]:
    import stable_baselines3

    return {
        "mrta": _mrta_version(),
        "torch": torch.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


# ---- the callback: progress, curve, checkpoints, snapshots ------------------------------------
def network_of(model: MicroBatchPPO) -> torch.nn.Module:
    """The network PPO trains (the policy's ``net``, what checkpoints hold)."""
    net = getattr(model.policy, "net", None)
    if not isinstance(net, torch.nn.Module):
        raise ValueError(f"{type(model.policy).__name__}: the policy has no network `net`")
    return net


def _steps(checkpoint: Checkpoint) -> int:
    """The steps of a training checkpoint (its resume state's counter)."""
    if checkpoint.resume is None:
        raise ValueError("checkpoint: holds no training state")
    return int(checkpoint.resume["num_timesteps"])


class TrainingMonitor(BaseCallback):
    """Progress bar, training curve, checkpoints and the resume snapshot of a run."""

    model: MicroBatchPPO

    def __init__(
        self,
        config: TrainConfig,
        out: Path,
        *,
        progress: bool = True,
        rows: list[dict[str, Any]] | None = None,
        episodes: int = 0,
        recent: list[float] | None = None,
        lengths: list[int] | None = None,
        wall_offset: float = 0.0,
        warm_start_report: dict[str, Any] | None = None,
        log: Callable[[str], None] = print,
    ) -> None:
        super().__init__()
        self.config, self.out = config, out
        self.progress = progress
        self.rows = list(rows or [])
        self.episodes = episodes
        self.recent: deque[float] = deque(recent or [], maxlen=100)
        self.wall_offset = wall_offset
        self.warm_start_report = warm_start_report
        self.log = log
        self.checkpoints: list[Path] = []
        self.snapshot: Checkpoint | None = None
        self._saved_at = time.perf_counter()
        self._bar: Any = None
        self._rollout_completions: list[float] = []
        self._rollout_lengths: list[int] = []
        self._resume_lengths = lengths
        self._lengths = np.zeros(0, dtype=np.int64)  # per env, from the training start
        self._last_boundary = 0
        self._rollout_t0 = self._update_t0 = time.perf_counter()
        self._rollout_s = 0.0
        self._start = time.perf_counter()

    # ---- SB3 hooks -------------------------------------------------------------------------
    def _on_training_start(self) -> None:
        self._lengths = np.zeros(self.training_env.num_envs, dtype=np.int64)
        if self._resume_lengths is not None:
            self._lengths[:] = self._resume_lengths
        self._last_boundary = self.model.num_timesteps
        if self.progress:
            from mrta.progress import progress

            self._bar = progress(
                total=self.config.steps,
                initial=self.model.num_timesteps,
                unit="step",
                desc=f"train {self.config.model}",
                file=sys.stderr,
                mininterval=0.5,
            )
        self._start = time.perf_counter()
        if self._bar is not None:
            per_epoch = math.ceil(
                self.config.rollout_per_env
                * self.training_env.num_envs
                / self.config.effective_batch
            )

            def hook(epoch: int, minibatches: int) -> None:
                self._set_postfix(
                    f"updating: epoch {epoch + 1}/{self.config.epochs}, "
                    f"minibatch {minibatches - epoch * per_epoch}/{per_epoch}"
                )
                self._bar.refresh()

            self.model.update_hook = hook

    def _on_rollout_start(self) -> None:
        if self.model.num_timesteps > self._last_boundary:
            self._boundary()
        mix = env_mix(self.training_env)
        if mix is not None:
            mix.steps = int(self.model.num_timesteps)
        self.snapshot = self.capture()
        if self.model.num_timesteps == 0 and self.config.init_from_expert:
            # The warm start can take an hour: keep it at once, so that a run killed before
            # its first save (a machine taken back) resumes with its warm start done.
            self.save(self.snapshot)
        self._rollout_t0 = time.perf_counter()
        self._set_postfix("collecting")

    def _on_step(self) -> bool:
        dones, infos = self.locals["dones"], self.locals["infos"]
        self._lengths += 1
        for i in np.flatnonzero(dones):
            rate = float(infos[i].get("completion_rate", 0.0))
            self._rollout_completions.append(rate)
            self._rollout_lengths.append(int(self._lengths[i]))
            self.recent.append(rate)
            self._lengths[i] = 0
            self.episodes += 1
        if self._bar is not None:
            self._bar.update(self.training_env.num_envs)
            if self.n_calls % 25 == 0:
                self._set_postfix("collecting")
        return True

    def _on_rollout_end(self) -> None:
        self._rollout_s = time.perf_counter() - self._rollout_t0
        self._update_t0 = time.perf_counter()
        self._set_postfix("updating")

    def _on_training_end(self) -> None:
        if self.model.num_timesteps > self._last_boundary:
            self._boundary()
        if self._bar is not None:
            self._bar.close()

    # ---- internals -------------------------------------------------------------------------
    def _set_postfix(self, phase: str) -> None:
        if self._bar is None:
            return
        mean = f"{np.mean(self.recent):.3f}" if self.recent else "-"
        self._bar.set_postfix_str(
            f"completion {mean} (last {len(self.recent)} ep), {phase}", refresh=False
        )

    def _boundary(self) -> None:
        """After an update: one curve row, and the checkpoints that are due."""
        now = self.model.num_timesteps
        values = self.model.logger.name_to_value
        comps = self._rollout_completions
        wall = self.wall_offset + time.perf_counter() - self._start
        row = {
            "timesteps": now,
            "updates": len(self.rows) + 1,
            "episodes": self.episodes,
            "completion_mean": float(np.mean(comps)) if comps else "",
            "completion_std": float(np.std(comps)) if comps else "",
            "episode_length_mean": float(np.mean(self._rollout_lengths))
            if self._rollout_lengths
            else "",
            "policy_loss": values.get("train/policy_gradient_loss", ""),
            "value_loss": values.get("train/value_loss", ""),
            "entropy_loss": values.get("train/entropy_loss", ""),
            "approx_kl": values.get("train/approx_kl", ""),
            "clip_fraction": values.get("train/clip_fraction", ""),
            "explained_variance": values.get("train/explained_variance", ""),
            "steps_per_s": (now - self._last_boundary) / max(self._rollout_s, 1e-9),
            "update_s": time.perf_counter() - self._update_t0,
            "wall_s": wall,
        }
        self.rows.append(row)
        write_curve(self.out / "curve.csv", self.rows)
        self._rollout_completions, self._rollout_lengths = [], []
        previous, self._last_boundary = self._last_boundary, now
        milestone = any(previous < m <= now for m in self.config.milestones)
        every = self.config.checkpoint_every
        due = milestone or (every > 0 and now // every > previous // every)
        due = due or now >= self.config.steps
        minutes = self.config.save_minutes
        due = due or (minutes > 0 and time.perf_counter() - self._saved_at >= 60 * minutes)
        if due:
            checkpoint = self.capture()
            state = self.save(checkpoint)
            if milestone:
                self.checkpoints.append(self.save_milestone(checkpoint))
            if state not in self.checkpoints:
                self.checkpoints.append(state)

    def capture(self) -> Checkpoint:
        """The resume state of the run now (at an update boundary)."""
        model = self.model
        opt_tensors, opt_meta = _optimizer_state(model.policy.optimizer)
        rng_tensors, rng_meta = _rng_state()
        envs = env_states(cast(VecEnv, model.get_env()))
        resume = {
            "num_timesteps": int(model.num_timesteps),
            "n_updates": int(model._n_updates),
            "episode_num": int(model._episode_num),
            "episode_starts": [bool(b) for b in np.asarray(model._last_episode_starts)],
            "envs": envs,
            "optimizer": opt_meta,
            "rng": rng_meta,
            "monitor": {
                "episodes": self.episodes,
                "recent": list(self.recent),
                "lengths": [int(n) for n in self._lengths],
                "wall_s": self.wall_offset + time.perf_counter() - self._start,
            },
        }
        training = training_metadata(self.config, int(model.num_timesteps), self.warm_start_report)
        net = network_of(model)
        weights = {k: v.detach().clone() for k, v in net.state_dict().items()}
        tensors = {k: v.detach().clone() for k, v in {**opt_tensors, **rng_tensors}.items()}
        return Checkpoint(
            self.config.model,
            dict(getattr(net, "arch", {})),
            weights,
            training,
            resume,
            tensors,
            self.config.observation or "v0",
        )

    def save(self, checkpoint: Checkpoint) -> Path:
        """Replace the resumable ``state.pt`` and ``model.pt`` (atomic writes)."""
        path = save_checkpoint(self.out / STATE_NAME, checkpoint)
        save_checkpoint(self.out / "model.pt", model_only(checkpoint))
        self._saved_at = time.perf_counter()
        return path

    def save_milestone(self, checkpoint: Checkpoint) -> Path:
        """The model alone at a milestone: ``checkpoints/step-N.pt``."""
        name = CHECKPOINT_NAME.format(_steps(checkpoint))
        return save_checkpoint(self.out / "checkpoints" / name, model_only(checkpoint))


def model_only(checkpoint: Checkpoint) -> Checkpoint:
    """The checkpoint without its resume state (what plugins load; a few MB less)."""
    return Checkpoint(
        checkpoint.model,
        checkpoint.arch,
        checkpoint.weights,
        checkpoint.training,
        observation=checkpoint.observation,
    )


def training_metadata(
    config: TrainConfig, steps: int, warm_start_report: dict[str, Any] | None
) -> dict[str, Any]:
    """The ``training`` section of a checkpoint."""
    return {
        "steps": steps,
        "seed": config.seed,
        "tasks": config.tasks,
        "robots": config.robots,
        "observation": config.observation,
        "config": config.to_dict(),
        "warm_start": warm_start_report,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "versions": versions(),
    }


def write_curve(path: Path, rows: list[dict[str, Any]]) -> None:
    """Write the training curve CSV atomically."""
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=CURVE_FIELDS, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: row.get(k, "") for k in CURVE_FIELDS})
    data = text.getvalue()
    atomic_write(path, lambda f: f.write(data))


def read_curve(path: Path) -> list[dict[str, Any]]:
    """The rows of a training curve CSV (numbers parsed)."""
    if not path.is_file():
        return []
    try:
        with open(path, encoding="utf-8", newline="") as handle:
            rows = list(csv.DictReader(handle))
    except (OSError, csv.Error, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot read the training curve ({exc})") from None
    out = []
    for row in rows:
        parsed: dict[str, Any] = {}
        for key, value in row.items():
            try:
                parsed[key] = (
                    int(value)
                    if key in ("timesteps", "updates", "episodes")
                    else (float(value) if value != "" else "")
                )
            except (TypeError, ValueError):
                raise ValueError(f"{path}: {key} = {value!r} is not a number") from None
        out.append(parsed)
    return out


def latest_checkpoint(out: Path) -> Path | None:
    """The run's ``state.pt``, else its checkpoint with the most steps in ``out/checkpoints``
    (None if there is none)."""
    if (out / STATE_NAME).is_file():
        return out / STATE_NAME
    found = sorted((out / "checkpoints").glob("step-*.pt"))
    return found[-1] if found else None


#: What a resume state must hold (key -> type), checked before it is used.
_RESUME_KEYS: dict[str, type | tuple[type, ...]] = {
    "num_timesteps": int,
    "n_updates": int,
    "episode_starts": list,
    "envs": list,
    "optimizer": dict,
    "rng": dict,
    "monitor": dict,
}
_MONITOR_KEYS: dict[str, type | tuple[type, ...]] = {
    "episodes": int,
    "recent": list,
    "lengths": list,
    "wall_s": (int, float),
}


def _check_resume_state(checkpoint: Checkpoint, path: Path) -> dict[str, Any]:
    """The resume state of a training checkpoint; ValueError naming what is missing."""
    state = checkpoint.resume
    if state is None:
        raise ValueError(f"checkpoint {path}: holds no training state (a model-only file)")
    for key, kind in _RESUME_KEYS.items():
        value = state.get(key)
        if isinstance(value, bool) or not isinstance(value, kind):
            raise ValueError(f"checkpoint {path}: resume state: {key} is missing or malformed")
    if state["num_timesteps"] < 0:
        raise ValueError(f"checkpoint {path}: resume state: num_timesteps is negative")
    monitor = state["monitor"]
    for key, kinds in _MONITOR_KEYS.items():
        value = monitor.get(key)
        if isinstance(value, bool) or not isinstance(value, kinds):
            raise ValueError(f"checkpoint {path}: resume state: monitor.{key} is malformed")
    n = len(state["envs"])
    if len(state["episode_starts"]) != n or len(monitor["lengths"]) != n:
        raise ValueError(f"checkpoint {path}: resume state: the per-env lists differ in length")
    for name in ("rng.torch", "rng.numpy_keys"):
        if name not in checkpoint.tensors:
            raise ValueError(f"checkpoint {path}: resume state: tensor {name} is missing")
    return state


def usable_checkpoint(
    out: Path, model: str, log: Callable[[str], None] = print
) -> tuple[Path, Checkpoint]:
    """The run's ``state.pt``, or else the newest checkpoint of ``out/checkpoints`` that reads
    and holds a training state (a run folder written before ``state.pt`` existed).

    An unreadable one (truncated, corrupt, digest mismatch, malformed) is skipped with a line
    saying so, and the previous one is tried; ValueError when none is usable.
    """
    found = sorted((out / "checkpoints").glob("step-*.pt"))
    if (out / STATE_NAME).is_file():
        found.append(out / STATE_NAME)
    if not found:
        raise ValueError(f"resume: {out} holds no {STATE_NAME} (nor checkpoints/step-N.pt)")
    problems: list[str] = []
    for path in reversed(found):
        try:
            checkpoint = load_checkpoint(path, model)
            _check_resume_state(checkpoint, path)
        except ValueError as exc:
            problems.append(str(exc))
            log(f"resume: cannot use {path.name}: {exc}")
            continue
        if problems:
            log(
                f"resume: falling back to the previous checkpoint {path.name}: the "
                f"{len(problems)} newer one(s) are unusable; their steps are trained again"
            )
        return path, checkpoint
    raise ValueError(
        f"resume: no usable checkpoint in {out} ({len(found)} tried; a state.pt committed "
        "to git can be taken back from the previous commit): " + "; ".join(problems)
    )


# ---- the run -----------------------------------------------------------------------------------
def _plan_rollout(config: TrainConfig, log: Callable[[str], None]) -> None:
    """Fix the rollout per env and the minibatch actually used (stored in the config)."""
    rollout = min(config.n_steps, config.steps)
    per_env = max(1 if config.n_envs > 1 else 2, math.ceil(rollout / config.n_envs))
    if per_env * config.n_envs != config.n_steps:
        log(
            f"note: rollout of {per_env * config.n_envs} steps ({per_env} per env) instead of "
            f"--n-steps {config.n_steps}"
            + (" (the run is shorter than one rollout)" if config.steps < config.n_steps else "")
        )
    batch = max(2, min(config.batch_size, per_env * config.n_envs))  # SB3 needs >= 2
    if batch != config.batch_size:
        log(
            f"note: minibatch of {batch} states (the rollout is smaller than --batch-size "
            f"{config.batch_size})"
        )
    config.rollout_per_env, config.effective_batch = per_env, batch


def init_checkpoint(config: TrainConfig) -> Checkpoint:
    """The checkpoint of ``config.init_from``, its architecture and observation made the
    run's: ``config.arch`` keeps only what it agrees on (ValueError naming the first key
    that differs, or an observation asked for that the checkpoint's network does not read).

    ``init_from`` is a checkpoint file, a run folder (its ``model.pt``) or the name of a model
    shipped with the learned model's plugin (``"default"``); the file must hold
    ``config.model``. An architecture key the checkpoint lacks is refused, unless the network
    lists it in ``GRAFTS`` (key -> the weights it adds, such as CapAM's ``distance_prior``):
    those weights are added to the trained ones as a fresh network starts them.
    """
    from mrta.rl.checkpoint import graft, resolve_checkpoint

    learned = config.learned()
    package = getattr(learned.network, "__module__", "").rpartition(".")[0] or None
    path = resolve_checkpoint(config.model, config.init_from, package)
    checkpoint = load_checkpoint(path, config.model)
    grafts: dict[str, tuple[str, ...]] = getattr(learned.network, "GRAFTS", {})
    for key, value in config.arch.items():
        if key in checkpoint.arch and checkpoint.arch[key] != value:
            raise ValueError(
                f"init_from: {path} holds a network with {key} = {checkpoint.arch[key]!r}, "
                f"the run asks for {value!r} (leave it out to fine-tune that network)"
            )
        if key not in checkpoint.arch and key not in grafts:
            raise ValueError(
                f"init_from: {path} holds a network without {key!r} in its architecture "
                f"({', '.join(sorted(checkpoint.arch))}): leave {key} out to fine-tune it"
            )
    added = {k: v for k, v in config.arch.items() if k not in checkpoint.arch}
    if added:
        checkpoint = graft(checkpoint, learned.network, added, str(path))
    if config.observation is not None and config.observation != checkpoint.observation:
        raise ValueError(
            f"init_from: {path} reads observation {checkpoint.observation!r}, the run asks "
            f"for {config.observation!r}"
        )
    check_weights_fit(
        learned.network, checkpoint.arch, checkpoint.weights, f"init_from: {path}", config.model
    )
    with contextlib.suppress(ValueError):  # inside the working tree: a portable record
        path = path.resolve().relative_to(Path.cwd().resolve())
    config.init_from = str(path)
    config.arch = dict(checkpoint.arch)
    config.observation = checkpoint.observation
    return checkpoint


def train(
    config: TrainConfig, *, progress: bool = True, log: Callable[[str], None] = print
) -> TrainResult:
    """Train a fresh model as ``config`` says (see the module docstring for the output)."""
    start = init_checkpoint(config) if config.init_from is not None else None
    config.resolve()
    config.validate()
    if config.device != "cpu":
        log(f"device: {config.device} ({training_device(config.device)})")
    out = Path(config.out)
    if latest_checkpoint(out) is not None:
        raise ValueError(
            f"out: {out} already holds a training run; continue it with "
            f"--resume {out} or choose another --out"
        )
    if config.threads:
        torch.set_num_threads(config.threads)
    _plan_rollout(config, log)
    env = make_vec_env(config)
    try:
        model = build_model(config, env)
        report = None
        source = None
        if start is not None:
            network_of(model).load_state_dict(start.weights)
            source = {"path": config.init_from, "steps": (start.training or {}).get("steps")}
            done = f" (trained {source['steps']} PPO steps)" if source["steps"] else ""
            log(f"init from {config.init_from}{done}: PPO starts from its weights")
        if config.init_from_expert:
            report = _warm_start(config, model, log, progress)
        out.mkdir(parents=True, exist_ok=True)
        if not (out / ".gitattributes").exists():
            atomic_write(out / ".gitattributes", lambda f: f.write(GITATTRIBUTES))
        write_json(
            out / "config.json",
            {
                "format": "mrta-train/1",
                "config": config.to_dict(),
                "versions": versions(),
                "warm_start": report,
                "init_from": source,
            },
            indent=2,
        )
        monitor = TrainingMonitor(config, out, progress=progress, warm_start_report=report, log=log)
        return _learn(model, monitor, config, config.steps, reset=True, log=log)
    finally:
        _close(env)


def resume(
    out: str | Path,
    *,
    steps: int | None = None,
    threads: int | None = None,
    precision: str | None = None,
    device: str | None = None,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> TrainResult:
    """Continue the run in ``out`` from its latest checkpoint (to ``steps`` in all).

    ``threads``, ``precision`` and ``device`` replace the run's for the rest of it (a machine
    of another kind: bfloat16 is fast only with bfloat16 units; a GPU lent for a while). The
    weights, optimizer and envs go on exactly; with another precision or device the later
    updates' rounding and random draws differ from an uninterrupted run's (only a CPU run
    resumed on the CPU continues bit for bit), and ``config.json`` records the new one."""
    out = Path(out)
    saved = read_json(out / "config.json") if (out / "config.json").is_file() else None
    if not isinstance(saved, dict) or saved.get("format") != "mrta-train/1":
        raise ValueError(f"resume: {out} is not a training run folder (no valid config.json)")
    config = TrainConfig.from_dict(saved["config"])
    if steps is not None:
        config.steps = steps
    if threads is not None:
        config.threads = threads
    if precision is not None and precision != config.precision:
        log(f"precision: {config.precision} until now, {precision} from here on")
        config.precision = precision
    if device is not None and device != config.device:
        log(f"device: {config.device} until now, {device} from here on")
        config.device = device
    config.validate()
    path, checkpoint = usable_checkpoint(out, config.model, log)
    state = _check_resume_state(checkpoint, path)
    done = int(state["num_timesteps"])
    if config.steps <= done:
        raise ValueError(
            f"steps: {config.steps} must be larger than the {done} steps the run at {path} has done"
        )
    # The network config.json describes must be the one the checkpoint's weights fill, checked
    # before it is built (a hostile config.json could ask for any width).
    check_weights_fit(
        config.learned().network, config.arch, checkpoint.weights, f"resume: {path}", config.model
    )
    if len(state["envs"]) != config.n_envs:
        raise ValueError(
            f"resume: {path} holds {len(state['envs'])} envs, the run has {config.n_envs}"
        )
    if config.threads:
        torch.set_num_threads(config.threads)
    env = make_vec_env(config)
    try:
        model = build_model(config, env)
        try:
            network_of(model).load_state_dict(checkpoint.weights)
        except RuntimeError as exc:
            raise ValueError(f"resume: {path}: weights do not fit ({exc})") from None
        _load_optimizer(model.policy.optimizer, checkpoint.tensors, state["optimizer"])
        mix = env_mix(env)
        if mix is not None:
            mix.steps = done
        model._last_obs = restore_env_states(env, state["envs"])
        model._last_episode_starts = np.asarray(state["episode_starts"], dtype=bool)
        model.num_timesteps = done
        model._n_updates = int(state["n_updates"])
        model._episode_num = int(state.get("episode_num", 0))
        _set_rng_state(checkpoint.tensors, state["rng"])
        rows = [r for r in read_curve(out / "curve.csv") if r["timesteps"] <= done]
        mon = state["monitor"]
        report = (checkpoint.training or {}).get("warm_start")
        monitor = TrainingMonitor(
            config,
            out,
            progress=progress,
            rows=rows,
            episodes=int(mon["episodes"]),
            recent=mon["recent"],
            lengths=mon["lengths"],
            wall_offset=float(mon["wall_s"]),
            warm_start_report=report,
            log=log,
        )
        write_json(out / "config.json", {**saved, "config": config.to_dict()}, indent=2)
        log(f"resuming {path} at step {done} of {config.steps}")
        return _learn(model, monitor, config, config.steps - done, reset=False, log=log)
    finally:
        _close(env)


def _close(env: VecEnv) -> None:
    """Close the envs; subprocess envs may already be gone after Ctrl-C."""
    with contextlib.suppress(EOFError, BrokenPipeError, ConnectionResetError, OSError):
        env.close()


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


@contextlib.contextmanager
def _stoppable() -> Iterator[None]:
    """While training, SIGINT (Ctrl-C, ``kill -INT``) and SIGTERM (``kill``) raise
    KeyboardInterrupt, so the run saves its last completed update and stops. A run started
    in the background by a script (``nohup ... &``) inherits SIGINT *ignored*, and plain
    ``kill`` would end it without a save: both are handled here (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        yield
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler)


def bf16_units() -> bool:
    """Whether this CPU has bfloat16 units (AVX-512 BF16 or AMX) that make ``bf16`` fast."""
    check = getattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", None)
    return bool(check()) if check is not None else True


def _learn(
    model: MicroBatchPPO,
    monitor: TrainingMonitor,
    config: TrainConfig,
    steps: int,
    *,
    reset: bool,
    log: Callable[[str], None],
) -> TrainResult:
    out = Path(config.out)
    if config.precision == "bf16" and not bf16_units():
        log(
            "warning: precision bf16 on a CPU without bfloat16 units (AVX-512 BF16, AMX): "
            "emulated, several times slower than fp32; resume with --precision fp32"
        )
    try:
        with _stoppable():
            model.learn(
                total_timesteps=steps,
                callback=monitor,
                log_interval=None,  # type: ignore[arg-type]  # None: SB3 never dumps its logs
                reset_num_timesteps=reset,
                progress_bar=False,
            )
    except KeyboardInterrupt:
        if monitor._bar is not None:
            monitor._bar.close()
        snapshot = monitor.snapshot
        if snapshot is None:
            log("interrupted before the first rollout: nothing to save")
            raise
        path = monitor.save(snapshot)
        done = _steps(snapshot)
        log(
            f"interrupted: saved {path} (the state after {done} steps, the last completed "
            f"update) and {out / 'model.pt'}; continue with `mrta train --resume {out}`"
        )
        return TrainResult(
            out,
            done,
            out / "model.pt",
            out / "curve.csv",
            [*monitor.checkpoints, path],
            monitor.warm_start_report,
            interrupted=True,
        )
    return TrainResult(
        out,
        int(model.num_timesteps),
        out / "model.pt",
        out / "curve.csv",
        monitor.checkpoints,
        monitor.warm_start_report,
    )


def _warm_start(
    config: TrainConfig, model: MicroBatchPPO, log: Callable[[str], None], progress: bool
) -> dict[str, Any]:
    from mrta.rl.expert import collect_expert_states, warm_start

    t0 = time.perf_counter()
    what = "the mix" if config.mix is not None else f"{config.tasks} tasks / {config.robots} robots"
    teacher = config.teacher_allocator()
    who = "BiG-MRTA" if teacher is None else repr(teacher)
    player = config.player_allocator()
    if player is None:
        log(f"warm start: playing {config.expert_episodes} {who} episodes of {what}")
    else:
        log(
            f"warm start: {config.init_from} plays {config.expert_episodes} episodes of {what}, "
            f"{who} labels every state (DAgger)"
        )
    # Scenario seeds apart from the PPO envs' (which draw from seed + env index).
    data = collect_expert_states(
        config.tasks,
        config.robots,
        config.expert_episodes,
        seed=1_000_003 * (config.seed + 1),
        generator=config.generator,
        observation=config.observation or "v1",
        mix=config.scenario_mix(),
        teacher=teacher,
        units=config.units,
        soft=config.expert_targets == "soft",
        player=player,
        progress=progress,
    )
    log(f"warm start: {len(data)} decision states in {time.perf_counter() - t0:.1f} s; fitting")
    report = warm_start(
        network_of(model),
        data,
        model=config.learned(),
        epochs=config.expert_epochs,
        lr=config.expert_lr,
        seed=config.seed,
        log=log,
        precision=config.precision,
        fit=config.expert_fit,
    )
    report["player"] = config.expert_player
    if report["agreement"] is None:
        log(f"warm start: done in {report['seconds']:.0f} s (the model gives no greedy output)")
        return report
    log(
        f"warm start: agreement with the {'teacher' if teacher is not None else 'expert'} on "
        f"{report['heldout_states']} held-out states "
        f"{report['agreement']:.3f} (exactly its action {report['agreement_exact']:.3f}; a "
        f"random feasible choice {report['agreement_random']:.3f}), "
        f"{report['seconds']:.0f} s"
    )
    return report
