"""The BiG-CAM IncentiveModel: a trained :class:`mrta_plugins.bigcam.network.BiGCAMNet` giving
the weights.

Evaluation uses the deterministic weights (the LogNormal mean, or the median if the model was
trained with ``--greedy median``); ``sample=True`` draws them from the LogNormal with the
episode's generator. Infeasible edges are 0. With ``bigraph="nearest"`` only the sub-bigraph of
the deciding robot, its ``peers`` nearest robots (by destination) and the ``tasks`` nearest
tasks that one of them can serve is weighted; every other edge is 0.
"""

from __future__ import annotations

import os
from typing import Any, cast

import numpy as np
import torch

from mrta.interfaces import IncentiveModel, TransportState
from mrta.nn.inputs import TaskCache, check_units, from_state, select, set_threads
from mrta.rl.checkpoint import load_network, resolve_checkpoint
from mrta_plugins.bigcam import network as bigcam_net
from mrta_plugins.bigcam.network import BiGCAMNet

BIGRAPHS = ("full", "nearest")
#: The package whose ``models/`` folder holds the shipped checkpoints.
PACKAGE = "mrta_plugins.bigcam"


class BiGCAMIncentive(IncentiveModel[TransportState]):
    """BiG-CAM's learned incentive.

    Args:
        checkpoint: a checkpoint file, a run folder (its ``model.pt``) or a shipped model's
            name; None: the shipped ``default`` model.
        network: a BiGCAMNet to use instead of a checkpoint (tests, experiments).
        bigraph: ``"full"`` (every robot and task, default) or ``"nearest"`` (the paper's).
        peers: robots besides the decider in the nearest bigraph (paper: 5).
        tasks: tasks in the nearest bigraph (paper: 50).
        greedy: ``"mean"`` or ``"median"`` deterministic weights (default: the model's own).
        sample: draw the weights from the LogNormal (episode generator) instead.
        threads: torch CPU threads (None: leave torch's setting).
        units: ``"auto"`` (default: the units the network was trained in, ``mrta train
            --units``; ``"paper"`` for every shipped model), ``"paper"`` (the scenario's
            numbers read as the paper's units) or ``"scenario"`` (a v0 network only: its
            scales mapped into the paper's first, :func:`mrta.features.units_v0`).
    """

    name = "bigcam"
    label = "BiG-CAM"  # how reports name it ("BiG-CAM (nearest)" on the reduced bigraph)

    def __init__(
        self,
        checkpoint: str | os.PathLike[str] | None = None,
        *,
        network: BiGCAMNet | None = None,
        bigraph: str = "full",
        peers: int = 5,
        tasks: int = 50,
        greedy: str | None = None,
        sample: bool = False,
        threads: int | None = None,
        units: str = "auto",
    ) -> None:
        trained_greedy = "mean"
        if network is None:
            path = resolve_checkpoint("bigcam", checkpoint, PACKAGE)
            loaded, checkpoint_data = load_network(path, "bigcam", BiGCAMNet)
            network = cast(BiGCAMNet, loaded)
            config = (checkpoint_data.training or {}).get("config") or {}
            trained_greedy = config.get("greedy", "mean")
        elif not isinstance(network, BiGCAMNet):
            raise ValueError(f"network: {type(network).__name__} is not a BiGCAMNet")
        if bigraph not in BIGRAPHS:
            raise ValueError(f"bigraph: {bigraph!r} must be one of {', '.join(BIGRAPHS)}")
        for key, value in (("peers", peers), ("tasks", tasks)):
            if (
                isinstance(value, bool)
                or not isinstance(value, int)
                or value < (0 if key == "peers" else 1)
            ):
                raise ValueError(
                    f"{key}: {value!r} must be an integer >= {0 if key == 'peers' else 1}"
                )
        self.greedy = greedy or trained_greedy
        bigcam_net.greedy_log_weights(torch.zeros(1), torch.ones(1), self.greedy)  # validates
        set_threads(threads)
        self.net = network.eval()
        #: The observation version the network reads (its feature widths; docs/env.md).
        self.observation: str = network.observation
        self.units = check_units(units, self.observation, getattr(self.net, "units", "paper"))
        self.bigraph, self.peers, self.n_tasks = bigraph, peers, tasks
        self.label = "BiG-CAM (nearest)" if bigraph == "nearest" else type(self).label
        self.sample = bool(sample)
        self.rng = np.random.default_rng(0)
        self._tasks = TaskCache()
        self._out: np.ndarray | None = None

    def __repr__(self) -> str:
        extra = f", peers={self.peers}, tasks={self.n_tasks}" if self.bigraph == "nearest" else ""
        return (
            f"BiGCAMIncentive(bigraph={self.bigraph!r}{extra}, greedy={self.greedy!r}, "
            f"sample={self.sample})"
        )

    def reset(self, scenario: Any, rng: np.random.Generator) -> None:
        self.rng = rng
        self._tasks.clear()

    # ---- the sub-bigraph -------------------------------------------------------------------
    def nodes(self, state: TransportState) -> tuple[np.ndarray, np.ndarray]:
        """The (sorted) robot and task indices whose edges are weighted now."""
        robot = max(state.robot, 0)
        if self.bigraph == "full":
            return np.arange(state.n_robots), np.arange(state.n_tasks)
        here = state.robot_xy[robot]
        active = ~state.robot_retired
        if self.observation != "v0":  # v1 masks failed robots too: they never decide again
            active = active & ~state.robot_failed
        peers = np.flatnonzero(active)
        peers = peers[peers != robot]
        d = np.linalg.norm(state.robot_xy[peers] - here, axis=1)
        robots = np.sort(np.append(peers[np.argsort(d, kind="stable")[: self.peers]], robot))
        tasks = np.flatnonzero(state.feasible[robots].any(0))
        d = np.linalg.norm(state.task_xy[tasks] - here, axis=1)
        return robots, np.sort(tasks[np.argsort(d, kind="stable")[: self.n_tasks]])

    def distribution(self, state: TransportState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N_R, N_T) mu and sigma of log W, and the edge mask (False outside the bigraph)."""
        robots, tasks = self.nodes(state)
        n_r, n_t = state.n_robots, state.n_tasks
        mu, sigma = np.zeros((n_r, n_t)), np.ones((n_r, n_t))
        edges = np.zeros((n_r, n_t), dtype=bool)
        if tasks.size == 0:
            return mu, sigma, edges
        x = from_state(state, observation=self.observation, units=self.units)
        full = self.bigraph == "full"
        if not full:
            x = select(x, tasks=torch.from_numpy(tasks), robots=torch.from_numpy(robots))
        live = torch.nonzero(x.task_mask[0]).flatten()
        if live.numel() < x.task_features.shape[1]:
            x = select(x, tasks=live)
        task_index = tasks[live.numpy()]
        with torch.inference_mode():
            encoding = (
                self._tasks.get(x, live, self.net.encode_tasks)
                if full
                else self.net.encode_tasks(x)
            )
            m, s, _ = self.net.forward_encoded(x, encoding)
            e = bigcam_net.edge_mask(x)
        block = np.ix_(robots, task_index)
        mu[block], sigma[block], edges[block] = (
            m[0].double().numpy(),
            s[0].double().numpy(),
            e[0].numpy(),
        )
        return mu, sigma, edges

    def weights(self, state: TransportState) -> np.ndarray:
        """(N_R, N_T) weights >= 0; 0 on infeasible edges and outside the bigraph."""
        mu, sigma, edges = self.distribution(state)
        if self.sample:
            z = mu + sigma * self.rng.standard_normal(mu.shape)
        else:
            z = mu + 0.5 * sigma * sigma if self.greedy == "mean" else mu
        return np.where(edges & state.feasible, np.exp(z), 0.0)
