"""The CapAM Policy: a trained :class:`mrta_plugins.capam.network.CapAMNet` deciding for one
robot."""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import torch
from scipy.special import logsumexp

from mrta.interfaces import DEPOT, Policy, TransportState
from mrta.nn.inputs import TaskCache, check_units, live_inputs, set_threads
from mrta.rl.checkpoint import load_network, resolve_checkpoint
from mrta_plugins.capam.network import CapAMNet, CapAMTasks

if TYPE_CHECKING:
    from mrta.allocator import Allocator

#: The package whose ``models/`` folder holds the shipped checkpoints.
PACKAGE = "mrta_plugins.capam"
#: The allocator whose action ``expert_bonus`` favours.
EXPERT = "bigmrta"
#: The largest ``expert_bonus`` (nats); from about 100 on, CapAM plays BiG-MRTA's action.
MAX_EXPERT_BONUS = 1000.0


def capam_network(
    checkpoint: str | os.PathLike[str] | None, network: CapAMNet | None, threads: int | None
) -> CapAMNet:
    """The CapAMNet a CapAM plugin plays, in eval mode: ``network`` if given (checked), else
    the checkpoint's (a file, a run folder or a shipped model's name; None: the shipped
    ``default``); torch's CPU threads set to ``threads`` (None: left)."""
    if network is None:
        path = resolve_checkpoint("capam", checkpoint, PACKAGE)
        loaded, _ = load_network(path, "capam", CapAMNet)
        network = cast(CapAMNet, loaded)
    elif not isinstance(network, CapAMNet):
        raise ValueError(f"network: {type(network).__name__} is not a CapAMNet")
    set_threads(threads)
    return network.eval()


def check_setting(name: str, value: object, high: float, unit: str) -> float:
    """A decision-time setting ``name`` as a float from 0 to ``high`` (inf: any finite number);
    a ValueError naming it otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        within = False
    else:
        within = math.isfinite(value) and 0.0 <= value <= high
    if not within:
        bound = "a number >= 0" if high == math.inf else f"a number from 0 to {high:g}"
        raise ValueError(f"{name}: {value!r} must be {bound} ({unit})")
    return float(value)  # type: ignore[arg-type]  # a number: checked above


def check_expert_bonus(value: object) -> float:
    """``expert_bonus`` as a float from 0 to :data:`MAX_EXPERT_BONUS`; a ValueError naming it
    otherwise."""
    return check_setting("expert_bonus", value, MAX_EXPERT_BONUS, "nats")


def check_min_trip(value: object) -> float:
    """``expert_bonus_min_trip`` as a finite float >= 0; a ValueError naming it otherwise."""
    return check_setting("expert_bonus_min_trip", value, math.inf, "mean task demands")


def trip_tasks(state: TransportState, robot: int) -> float:
    """How many mean task demands ``robot``'s payload C_max holds: its capacity over the mean
    demand of the tasks released so far (known information only; inf before any release)."""
    demand = state.scenario.demand[state.task_released]
    if not demand.size:
        return float("inf")
    return float(state.scenario.robot_capacity[robot]) * demand.size / float(demand.sum())


def with_bonus(logp: np.ndarray, action: int, bonus: float) -> np.ndarray:
    """Log-probabilities ``logp`` (-inf where infeasible) with ``bonus`` nats on ``action``,
    normalised again; an infeasible ``action`` changes nothing."""
    if not np.isfinite(logp[action]):
        return logp
    out = logp.copy()
    out[action] += bonus
    return out - logsumexp(out)


class CapAMPolicy(Policy[TransportState]):
    """CapAM: the most probable action of the network (or a sample, ``sample=True``).

    Args:
        checkpoint: a checkpoint file, a run folder (its ``model.pt``) or a shipped model's
            name; None: the shipped ``default`` model.
        network: a CapAMNet to use instead of a checkpoint (tests, experiments).
        sample: sample the action from the policy (with the episode's generator) instead of
            taking the most probable one.
        threads: torch CPU threads (None: leave torch's setting).
        units: ``"auto"`` (default): the units the network was trained in (``mrta train
            --units``; ``"paper"`` for every shipped model); ``"paper"``: the scenario's
            numbers are read as the paper's km, s and demand units; ``"scenario"`` (a v0
            network only): its own scales are mapped into the paper's first
            (:func:`mrta.features.units_v0`), for instances in other units.
        expert_bonus: nats added to the log-probability of BiG-MRTA's action for the robot
            (its task in BiG-MRTA's matching of the same state, or the depot), the result
            normalised again: the network overrules the expert only where it prefers another
            action by more than the bonus (0: the network alone; large: BiG-MRTA wherever
            its action is feasible). None (default): the value the checkpoint records
            (:func:`mrta.rl.checkpoint.decision_settings`; 0 if none). docs/learned.md,
            "The expert bonus".
        expert_bonus_min_trip: the bonus applies only at decisions where the deciding
            robot's payload holds at least this many mean task demands (its C_max over the
            mean demand of the released tasks: :func:`trip_tasks`), the regime where a trip
            serves many tasks; 0: at every decision. None (default): the value the checkpoint
            records (0 if none).
    """

    name = "capam"
    label = "CapAM"  # how reports name it

    def __init__(
        self,
        checkpoint: str | os.PathLike[str] | None = None,
        *,
        network: CapAMNet | None = None,
        sample: bool = False,
        threads: int | None = None,
        units: str = "auto",
        expert_bonus: float | None = None,
        expert_bonus_min_trip: float | None = None,
    ) -> None:
        self.net = capam_network(checkpoint, network, threads)
        #: The observation version the network reads (its feature widths; docs/env.md).
        self.observation: str = self.net.observation
        self.units = check_units(units, self.observation, getattr(self.net, "units", "paper"))
        recorded = getattr(self.net, "decision", {})
        if expert_bonus is None:
            expert_bonus = recorded.get("expert_bonus", 0.0)
        if expert_bonus_min_trip is None:
            expert_bonus_min_trip = recorded.get("expert_bonus_min_trip", 0.0)
        #: Nats on BiG-MRTA's action (0: the network decides alone).
        self.expert_bonus = check_expert_bonus(expert_bonus)
        #: The smallest trip, in mean task demands, at which the bonus applies (0: always).
        self.expert_bonus_min_trip = check_min_trip(expert_bonus_min_trip)
        self.sample = bool(sample)
        self.rng = np.random.default_rng(0)
        self._tasks = TaskCache()
        self._expert: Allocator | None = None
        if self.expert_bonus:
            from mrta.allocator import Allocator

            self._expert = Allocator(EXPERT)

    def __repr__(self) -> str:
        units = f", units={self.units!r}" if self.units != "paper" else ""
        bonus = f", expert_bonus={self.expert_bonus:g}" if self.expert_bonus else ""
        if self.expert_bonus and self.expert_bonus_min_trip:
            bonus += f", expert_bonus_min_trip={self.expert_bonus_min_trip:g}"
        return f"CapAMPolicy(hidden={self.net.arch['hidden']}, sample={self.sample}{units}{bonus})"

    def reset(self, scenario: Any, rng: np.random.Generator) -> None:
        self.rng = rng
        self._tasks.clear()
        if self._expert is not None:  # its own generator: the episode's draws stay CapAM's
            self._expert.reset(scenario, np.random.default_rng(0))

    def log_probs(self, state: TransportState, robot: int) -> np.ndarray:
        """(1 + N_T,) log-probabilities of ``robot``'s actions (-inf where infeasible)."""
        x, live = live_inputs(state, robot, self.observation, self.units)
        with torch.inference_mode():
            tasks: CapAMTasks = self._tasks.get(x, live, self.net.encode_tasks)
            logp, _ = self.net.forward_encoded(x, tasks)
        out = np.full(1 + state.n_tasks, -np.inf)
        out[0] = float(logp[0, 0])
        out[1 + live.numpy()] = logp[0, 1:].double().numpy()
        if self._expert is not None and trip_tasks(state, robot) >= self.expert_bonus_min_trip:
            out = with_bonus(out, self._expert.decide(state, robot), self.expert_bonus)
        return out

    def decide(self, state: TransportState, robot: int) -> int:
        logp = self.log_probs(state, robot)
        if self.sample:
            p = np.exp(logp - logp.max())
            return int(self.rng.choice(p.size, p=p / p.sum()))
        action = int(np.argmax(logp))
        return DEPOT if not np.isfinite(logp[action]) else action
