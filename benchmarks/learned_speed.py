"""Speed of the learned allocators on CPU: inference per decision and PPO training throughput.

    .venv/bin/python benchmarks/learned_speed.py                    # untrained h=128 networks
    .venv/bin/python benchmarks/learned_speed.py --capam runs/capam/model.pt \
        --bigcam runs/bigcam/model.pt --threads 2

Inference: BiG-MRTA plays each scenario; at every decision that has a choice the learned
allocator is asked too (under ``torch.inference_mode``, timed with perf_counter) and the
expert's action is applied, so every model is timed on the same realistic states, in episode
order (the task-encoding cache behaves as in a real episode), whatever its quality. BiG-CAM's
time includes building the weights and the hungarian matching. Training: PPO at 50/6 with 1 and
2 envs: env steps per second while collecting rollouts, and overall (collection + the update
of that rollout, setup excluded).
Numbers go to docs/learned.md; nothing here is asserted.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from mrta import Allocator, CollectiveTransport, generate_scenario
from mrta_plugins.bigcam.incentive import BiGCAMIncentive
from mrta_plugins.bigcam.network import BiGCAMNet
from mrta_plugins.capam.network import CapAMNet
from mrta_plugins.capam.policy import CapAMPolicy


def allocators(args: argparse.Namespace) -> dict[str, Allocator]:
    torch.manual_seed(0)
    capam = CapAMPolicy(args.capam) if args.capam else CapAMPolicy(network=CapAMNet())
    full = BiGCAMIncentive(args.bigcam) if args.bigcam else BiGCAMIncentive(network=BiGCAMNet())
    nearest = BiGCAMIncentive(network=full.net, bigraph="nearest")
    return {
        "capam": Allocator(policy=capam, check=False),
        "bigcam (full)": Allocator(incentive=full, check=False),
        "bigcam (nearest 6x50)": Allocator(incentive=nearest, check=False),
        "bigmrta": Allocator("bigmrta", check=False),
    }


def time_decisions(
    models: dict[str, Allocator], n_tasks: int, n_robots: int, seeds: list[int], max_decisions: int
) -> dict[str, np.ndarray]:
    """Seconds per decision of every model on BiG-MRTA's trajectories."""
    problem, expert = CollectiveTransport(), Allocator("bigmrta", check=False)
    times: dict[str, list[float]] = {name: [] for name in models}
    clock = time.perf_counter
    for seed in seeds:
        scenario = generate_scenario(n_tasks, n_robots, seed=seed)
        rng = np.random.default_rng(seed)
        for model in models.values():
            model.reset(scenario, rng)
        state, n = problem.reset(scenario), 0
        for robot, has_choice in problem.decisions(state):
            if n >= max_decisions:
                break
            action = 0
            if has_choice:
                n += 1
                with torch.inference_mode():
                    for name, model in models.items():
                        t0 = clock()
                        model.decide(state, robot)
                        times[name].append(clock() - t0)
                action = expert.decide(state, robot)
            problem.step(state, robot, action)
    return {name: np.asarray(t) for name, t in times.items()}


def training_speed(model: str, n_envs: int, steps: int, threads: int) -> dict[str, float]:
    from mrta.rl import train as training

    out = Path(tempfile.mkdtemp(prefix="mrta-bench-"))
    try:
        config = training.TrainConfig(
            model=model,
            out=str(out),
            steps=steps,
            n_envs=n_envs,
            n_steps=steps,
            batch_size=min(512, steps),
            micro_batch=512,
            epochs=1,
            threads=threads,
            seed=0,
        )
        training.train(config, progress=False, log=lambda s: None)
        row = training.read_curve(out / "curve.csv")[-1]
        collect, update = float(row["steps_per_s"]), float(row["update_s"])
        return {
            "collect": collect,
            "update_s": update,
            "overall": steps / (steps / collect + update),
        }
    finally:
        shutil.rmtree(out, ignore_errors=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--capam", default=None, help="CapAM checkpoint (default: untrained h=128)")
    p.add_argument("--bigcam", default=None, help="BiG-CAM checkpoint (default: untrained)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--small-scenarios", type=int, default=5, help="50/6 scenarios (5)")
    p.add_argument(
        "--large-decisions",
        type=int,
        default=300,
        help="decisions timed on the 500/120 scenario (300; 0 = the whole episode)",
    )
    p.add_argument(
        "--train-steps",
        type=int,
        default=2048,
        help="PPO steps per training measurement (2048; 0 = skip)",
    )
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    models = allocators(args)
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} thread(s); "
        "inference per decision on BiG-MRTA's trajectories (ms)"
    )
    print(
        f"{'size':>8}  {'allocator':<22} {'decisions':>9} {'mean':>8} {'median':>8} "
        f"{'p90':>8} {'sum s':>8}"
    )
    for (n_t, n_r), seeds, cap in [
        ((50, 6), list(range(args.small_scenarios)), 10**9),
        ((500, 120), [0], args.large_decisions or 10**9),
    ]:
        time_decisions(models, n_t, n_r, [1000], 5)  # warm-up
        result = time_decisions(models, n_t, n_r, seeds, cap)
        for name, t in result.items():
            ms = t * 1e3
            print(
                f"{n_t:>4}/{n_r:<3}  {name:<22} {t.size:>9} {ms.mean():>8.3f} "
                f"{np.median(ms):>8.3f} {np.percentile(ms, 90):>8.3f} "
                f"{t.sum() / len(seeds):>8.3f}"
            )
    if args.train_steps:
        print(
            f"\nPPO training at 50/6, {args.train_steps} steps, h=128, 1 epoch of minibatches "
            "of 512 (env steps/s)"
        )
        print(f"{'model':<8} {'envs':>4} {'collect':>10} {'update s':>9} {'overall':>9}")
        for model in ("capam", "bigcam"):
            for n_envs in (1, 2):
                r = training_speed(model, n_envs, args.train_steps, args.threads)
                print(
                    f"{model:<8} {n_envs:>4} {r['collect']:>10.1f} {r['update_s']:>9.2f} "
                    f"{r['overall']:>9.1f}"
                )


if __name__ == "__main__":
    main()
