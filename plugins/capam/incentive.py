"""CapAM matched: CapAM's action probabilities of every robot as bigraph weights.

CapAM (:mod:`mrta_plugins.capam.policy`) picks the deciding robot's task alone. This
IncentiveModel reads the same network for every robot, each as the decider of the current
state, and weights edge (r, i) with ``p_r(i)``, the probability CapAM gives robot r taking task
i; the hungarian matcher then takes the maximum-weight matching and the decider goes to its
matched task. A decider the matching leaves unmatched takes its own most probable task
(``unmatched="best"``, the default, chosen on validation: docs/learned.md) or waits at the
depot as BiG-MRTA's robots do (``unmatched="depot"``). The decider's row is exactly CapAM's own
distribution (tests/test_capam.py checks it); what the matching adds is that a task another
robot wants more is left to it.

Only the current state is read (every robot's destination, range, payload and next decision
time, the released tasks): it is online like every allocator (docs/problem.md).
``Allocator("capam-matched")``; docs/learned.md, "CapAM matched".
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import torch

from mrta.interfaces import IncentiveModel, TransportState, check_unmatched
from mrta.nn.inputs import TaskCache, check_units, live_inputs
from mrta_plugins.capam.network import CapAMNet
from mrta_plugins.capam.policy import capam_network

#: The shipped CapAM model ``capam-matched`` plays by default: since session 27 the shipped
#: ``default`` (validated under the matching: +3.87 points over BiG-MRTA on the 240 validation
#: scenarios, +2.63 over ``ft``; docs/learned.md, "CapAM matched"). Sessions 10-26 played
#: ``ft``, the fine-tuned model shipped as ``default`` in sessions 7-10 (``checkpoint="ft"``).
#: A new CapAM ``default`` is validated under the matching too before it ships.
MATCHED_MODEL = "default"


class CapAMIncentive(IncentiveModel[TransportState]):
    """Weights ``p_r(i)``: CapAM's probability of robot r taking task i (0 where infeasible).

    Args:
        checkpoint: a checkpoint file, a run folder (its ``model.pt``) or a shipped model's
            name; None: the shipped CapAM (:data:`MATCHED_MODEL`, ``"default"`` since session
            27; ``"ft"`` plays the model of sessions 10-26).
        network: a CapAMNet to use instead of a checkpoint (tests, experiments).
        threads: torch CPU threads (None: leave torch's setting).
        units: ``"auto"`` (default), ``"paper"`` or ``"scenario"`` (a v0 network only), as
            :class:`mrta_plugins.capam.policy.CapAMPolicy`.
        unmatched: what the Allocator does with a decider the matching leaves unmatched:
            ``"best"`` (default: it takes its own most probable task, CapAM's choice among
            its tasks) or ``"depot"`` (it waits, as BiG-MRTA's robots do); see
            :class:`mrta.Allocator`.

    ``weights`` returns a fresh (N_R, N_T) array of probabilities in [0, 1].
    """

    name = "capam-matched"
    problems = ("collective-transport",)
    label = "CapAM (matched)"  # how reports name it

    def __init__(
        self,
        checkpoint: str | os.PathLike[str] | None = None,
        *,
        network: CapAMNet | None = None,
        threads: int | None = None,
        units: str = "auto",
        unmatched: str = "best",
    ) -> None:
        if checkpoint is None and network is None:
            checkpoint = MATCHED_MODEL
        self.net = capam_network(checkpoint, network, threads)
        #: The observation version the network reads (its feature widths; docs/env.md).
        self.observation: str = self.net.observation
        self.units = check_units(units, self.observation, getattr(self.net, "units", "paper"))
        #: What an unmatched decider does (the Allocator's rule unless it is given another).
        self.unmatched = check_unmatched(unmatched)
        self._tasks = TaskCache()

    def __repr__(self) -> str:
        units = f", units={self.units!r}" if self.units != "paper" else ""
        rule = f", unmatched={self.unmatched!r}" if self.unmatched != "best" else ""
        return f"CapAMIncentive(hidden={self.net.arch['hidden']}{units}{rule})"

    def reset(self, scenario: Any, rng: np.random.Generator) -> None:
        self._tasks.clear()

    def log_probs(self, state: TransportState, robots: np.ndarray | None = None) -> np.ndarray:
        """(Q, 1 + N_T) log-probabilities of the actions of ``robots`` (indices; None: every
        robot), each read as the decider of ``state``; column 0 is the depot, -inf marks an
        infeasible action."""
        x, live = live_inputs(state, None, self.observation, self.units)
        index = None if robots is None else torch.from_numpy(np.asarray(robots, dtype=np.int64))
        n_q = state.n_robots if robots is None else len(robots)
        out = np.full((n_q, 1 + state.n_tasks), -np.inf)
        with torch.inference_mode():
            tasks = self._tasks.get(x, live, self.net.encode_tasks)
            logp = self.net.forward_robots(x, tasks, index)[0].double().numpy()
        out[:, 0] = logp[:, 0]
        out[:, 1 + live.numpy()] = logp[:, 1:]
        return out

    def weights(self, state: TransportState) -> np.ndarray:
        """(N_R, N_T) probabilities ``p_r(i)``; 0 on infeasible edges.

        Only the robots with a feasible edge are read (the others have only zeros), and none
        when the decider has no feasible edge: it goes to the depot whatever the weights, so
        they are all 0 then.
        """
        feasible = state.feasible
        out = np.zeros(feasible.shape)
        robot = state.robot
        if robot >= 0 and not feasible[robot].any():
            return out
        rows = np.flatnonzero(feasible.any(1))
        if rows.size == 0:
            return out
        logp = self.log_probs(state, rows)[:, 1:]
        out[rows] = np.exp(logp, where=feasible[rows], out=np.zeros(logp.shape))
        return out
