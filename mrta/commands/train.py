"""``mrta train NAME``: train a learned allocator with PPO (needs ``mrta[rl]``).

    mrta train bigcam --tasks 50 --robots 6 --steps 20000 --seed 0 --out runs/bigcam
    mrta train --resume runs/bigcam --steps 40000
    mrta run --allocator bigcam --checkpoint runs/bigcam/model.pt
    mrta train capam --mix all --init-from-expert --out training/capam   # sizes and variants

The long runs and their exact commands: training/README.md.

``NAME`` is any installed learned model (``mrta plugins`` lists them under ``learned``): the
built-in ``capam`` and ``bigcam``, or a third party's (docs/learned.md, "Adding a learned
model"); nothing here knows any of them.

Defaults are the paper's (docs/evaluation.md): 5M steps, a rollout buffer of 50 000 steps and a
minibatch of 10 000; see docs/learned.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from mrta.commands._options import (
    add_generator_options,
    generator_kwargs,
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
    probability,
)
from mrta.features import OBSERVATIONS, UNITS
from mrta.rl.learned import learned_model, learned_names

#: Kept in step with mrta.rl: these are imported here without torch (``mrta train --help``).
PRESETS = ("sizes", "variants", "all")
VECS = ("batched", "dummy", "subproc")
PRECISIONS = ("fp32", "bf16")
EXPERT_PLAYERS = ("teacher", "self")

#: The network flags of ``mrta train`` and their ``arch`` keys (a model's defaults otherwise).
ARCH_FLAGS = ("hidden", "layers", "powers", "hops", "heads")


def arch_item(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` of ``--arch``: VALUE as an int, a number, true/false, or text."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip().isidentifier():
        raise argparse.ArgumentTypeError(f"{text!r} must be KEY=VALUE, e.g. hidden=64")
    lowered = value.strip().lower()
    parsed: Any = value
    if lowered in ("true", "false"):
        parsed = lowered == "true"
    else:
        for cast in (int, float):
            try:
                parsed = cast(value)
                break
            except ValueError:
                pass
    return key.strip(), parsed


def add_parser(sub: argparse._SubParsersAction) -> None:
    names = learned_names()
    p = sub.add_parser(
        "train",
        help="train a learned allocator (capam, bigcam, ...) with PPO",
        description="Train a learned allocator with PPO (stable-baselines3) on generated "
        "scenarios. Writes OUT/config.json, OUT/curve.csv, OUT/state.pt (resumable, replaced "
        "at every save), OUT/model.pt and OUT/checkpoints/step-N.pt (the model at the paper's "
        "milestones): a folder meant for git. Ctrl-C saves; --resume OUT continues exactly.",
    )
    p.add_argument(
        "model",
        nargs="?",
        choices=names,
        metavar="MODEL",
        help=f"an installed learned model: {', '.join(names) or 'none'}",
    )
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/MODEL)")
    p.add_argument(
        "--resume",
        type=Path,
        default=None,
        metavar="DIR",
        help="continue the run in DIR from its latest checkpoint (its saved options "
        "are used; --steps may raise the total)",
    )
    p.add_argument(
        "--steps", type=positive_int, default=None, help="total env steps (default 5000000)"
    )
    add_generator_options(p)
    m = p.add_argument_group("what the model sees and plays (docs/env.md)")
    m.add_argument(
        "--mix",
        default=None,
        metavar="NAME|FILE",
        help="train on a mixture of sizes and variants instead of --tasks/--robots and the "
        f"generator options: {', '.join(PRESETS)} (sizes 50/6 ... 250/60 and the variant "
        "suites; docs/training.md), or a JSON file of a ScenarioMix",
    )
    m.add_argument(
        "--curriculum-steps",
        type=nonnegative_int,
        default=0,
        metavar="N",
        help="with --mix: ramp the sizes in from the smallest over the first N steps (0: off)",
    )
    m.add_argument(
        "--observation",
        choices=OBSERVATIONS,
        default=None,
        help="v1: scale-free, variant-aware (default for capam and bigcam); v0: the paper's "
        "features (what the shipped models read)",
    )
    m.add_argument(
        "--units",
        choices=UNITS,
        default="paper",
        help="observation v0: read the scenarios' numbers as the paper's units (default) or "
        "mapped into them first (scenario: as the plugins' units=scenario; a model so "
        "trained plays that way by default)",
    )
    g = p.add_argument_group("PPO (defaults: the paper's settings)")
    g.add_argument("--n-envs", type=positive_int, default=1, help="vectorised envs (default 1)")
    g.add_argument(
        "--vec",
        choices=VECS,
        default="batched",
        help="batched: every env in one VecEnv, observations written in place (default); "
        "dummy / subproc: SB3's VecEnvs of the one-episode TrainingEnv",
    )
    g.add_argument(
        "--precision",
        choices=PRECISIONS,
        default=None,
        help="bf16: the networks' matrix products in bfloat16 (CPU autocast; fast on CPUs "
        "with AMX or AVX-512 BF16, emulated and slow elsewhere); fp32 (default); with "
        "--resume: the run's from here on",
    )
    g.add_argument(
        "--device",
        default=None,
        help="where PPO and the warm start compute: cpu (default), cuda, cuda:N, or auto (the "
        "GPU where torch sees one); the envs and the files stay on the CPU; with --resume: "
        "the run's from here on",
    )
    g.add_argument(
        "--no-compact",
        action="store_true",
        help="compute the networks on the padded batch (default: on the live tasks only)",
    )
    g.add_argument(
        "--n-steps",
        type=positive_int,
        default=50_000,
        help="rollout buffer: env steps per update, all envs together (50000)",
    )
    g.add_argument(
        "--batch-size", type=positive_int, default=10_000, help="PPO minibatch, states (10000)"
    )
    g.add_argument(
        "--micro-batch",
        type=positive_int,
        default=1_000,
        help="states per backward pass, memory only (1000)",
    )
    g.add_argument("--epochs", type=positive_int, default=10, help="PPO epochs per update (10)")
    g.add_argument("--lr", type=positive_float, default=1e-4, help="Adam learning rate (1e-4)")
    g.add_argument("--gamma", type=probability, default=1.0, help="discount (1.0)")
    g.add_argument("--gae-lambda", type=probability, default=0.95, help="GAE lambda (0.95)")
    g.add_argument("--clip-range", type=positive_float, default=0.2, help="PPO clip (0.2)")
    g.add_argument("--ent-coef", type=nonnegative_float, default=0.0, help="entropy bonus (0)")
    g.add_argument("--vf-coef", type=positive_float, default=0.5, help="value loss weight (0.5)")
    g.add_argument(
        "--max-grad-norm", type=positive_float, default=0.5, help="gradient clipping (0.5)"
    )
    g.add_argument(
        "--target-kl",
        type=positive_float,
        default=None,
        help="stop an update early past this KL (off)",
    )
    a = p.add_argument_group("network (defaults: the model's own; capam and bigcam: the paper's)")
    a.add_argument("--hidden", type=positive_int, default=None, help="embedding width h (128)")
    a.add_argument("--layers", type=positive_int, default=None, help="GCAPS layers (2)")
    a.add_argument("--powers", type=positive_int, default=None, help="GCAPS moments P (3)")
    a.add_argument(
        "--hops", type=nonnegative_int, default=None, help="GCAPS Laplacian powers K (2)"
    )
    a.add_argument("--heads", type=positive_int, default=None, help="attention heads (8)")
    a.add_argument(
        "--arch",
        type=arch_item,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any other hyperparameter of the model's network (repeatable)",
    )
    b = p.add_argument_group("exploration (models that take it: bigcam)")
    b.add_argument(
        "--exploration",
        choices=("sample", "epsilon", "decider"),
        default="sample",
        help="sample every feasible weight (default, exact log-probability), the "
        "paper's epsilon-greedy, or the deciding robot's row alone (decider)",
    )
    b.add_argument(
        "--epsilon", type=probability, default=0.2, help="epsilon of --exploration epsilon (0.2)"
    )
    b.add_argument(
        "--greedy",
        choices=("mean", "median"),
        default="mean",
        help="deterministic weights: the LogNormal mean (default) or median",
    )
    b.add_argument(
        "--log-prob",
        choices=("sum", "mean"),
        default="sum",
        help="PPO's log-probability of a weight matrix: summed over the feasible edges (the "
        "density; default) or their mean (a per-edge ratio: at 250 tasks the summed one moves "
        "by units per minibatch, docs/training.md)",
    )
    c = p.add_argument_group("checkpoints and warm start")
    c.add_argument(
        "--checkpoint-every",
        type=nonnegative_int,
        default=0,
        help="also replace OUT/state.pt every N steps (0: only the milestones, --save-minutes "
        "and the end)",
    )
    c.add_argument(
        "--save-minutes",
        type=nonnegative_float,
        default=10.0,
        help="replace OUT/state.pt at least every N minutes of training (10; 0: off)",
    )
    c.add_argument(
        "--init-from",
        metavar="CHECKPOINT",
        help="start PPO from this model's weights (fine-tuning): a checkpoint file, a run "
        "folder (its model.pt) or a shipped model's name (default); its architecture and "
        "observation are the run's, the optimizer and step count start afresh",
    )
    c.add_argument(
        "--init-from-expert",
        action="store_true",
        help="before PPO, fit the network on BiG-MRTA's decisions (capam) or weights (bigcam), "
        "or on a --teacher's decisions (with --init-from: distil it into a trained model)",
    )
    c.add_argument(
        "--expert-episodes",
        type=positive_int,
        default=100,
        help="BiG-MRTA episodes of the warm start (100)",
    )
    c.add_argument(
        "--expert-epochs", type=positive_int, default=20, help="epochs of the warm start fit (20)"
    )
    c.add_argument(
        "--expert-lr",
        type=positive_float,
        default=1e-3,
        help="Adam learning rate of the warm start fit (1e-3; smaller to distil a teacher "
        "into a trained model, --init-from)",
    )
    c.add_argument(
        "--expert-fit",
        choices=("all", "value"),
        default="all",
        help="what the warm start fits: the imitation and the value (all), or the value alone "
        "(value: for a network that starts as the expert, --arch prior=expert)",
    )
    c.add_argument(
        "--expert-targets",
        choices=("actions", "soft"),
        default="actions",
        help="what the warm start's decision loss fits: the teacher's actions (actions), or "
        "its whole action distribution (soft: a learned teacher distilled, e.g. --teacher "
        "capam into a smaller --hidden)",
    )
    c.add_argument(
        "--expert-player",
        choices=EXPERT_PLAYERS,
        default="teacher",
        help="who plays the warm start's episodes: the teacher (teacher), or the --init-from "
        "model while the teacher labels every state it visits (self: one round of DAgger)",
    )
    c.add_argument(
        "--teacher",
        default="bigmrta",
        metavar="ALLOCATOR",
        help="the allocator whose decisions the warm start fits (bigmrta; e.g. rollout: the "
        "rollout planner, distilled); the weights and values stay BiG-MRTA's targets",
    )
    c.add_argument(
        "--teacher-option",
        type=arch_item,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an option of the teacher (repeatable), e.g. k=5",
    )
    p.add_argument(
        "--threads", type=nonnegative_int, default=0, help="torch CPU threads (0: torch's default)"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _arch(args: argparse.Namespace, defaults: dict[str, Any]) -> dict[str, Any]:
    """The model's default hyperparameters, then the network flags given, then ``--arch``."""
    arch = dict(defaults)
    arch.update({k: getattr(args, k) for k in ARCH_FLAGS if getattr(args, k) is not None})
    arch.update(dict(args.arch))
    return arch


def _mix(value: str | None) -> Any:
    """``--mix``: a preset's name, or the content of a JSON file of a mix."""
    if value is None or value in PRESETS:
        return value
    path = Path(value)
    if not path.is_file():
        raise ValueError(f"--mix: {value!r} is neither a preset ({', '.join(PRESETS)}) nor a file")
    from mrta.files import read_json

    return read_json(path)


def run(args: argparse.Namespace) -> int:
    try:
        from mrta.rl import train as training
    except ImportError as exc:
        raise ValueError(
            f"training needs torch and stable-baselines3 (pip install 'mrta[rl]'): {exc}"
        ) from None
    progress = not args.no_progress
    if args.resume is not None:
        result = training.resume(
            args.resume,
            steps=args.steps,
            threads=args.threads or None,
            precision=args.precision,
            device=args.device,
            progress=progress,
        )
    else:
        if args.model is None:
            names = ", ".join(learned_names()) or "none is installed"
            raise ValueError(f"model: give a learned model ({names}) or --resume DIR")
        config = training.TrainConfig(
            model=args.model,
            mix=_mix(args.mix),
            curriculum_steps=args.curriculum_steps,
            observation=args.observation,
            units=args.units,
            precision=args.precision or "fp32",
            device=args.device or "cpu",
            compact=not args.no_compact,
            save_minutes=args.save_minutes,
            out=str(args.out or Path("runs") / args.model),
            tasks=args.tasks,
            robots=args.robots,
            generator=generator_kwargs(args),
            steps=args.steps or 5_000_000,
            seed=args.seed,
            n_envs=args.n_envs,
            vec=args.vec,
            n_steps=args.n_steps,
            batch_size=args.batch_size,
            micro_batch=args.micro_batch,
            epochs=args.epochs,
            lr=args.lr,
            gamma=args.gamma,
            gae_lambda=args.gae_lambda,
            clip_range=args.clip_range,
            ent_coef=args.ent_coef,
            vf_coef=args.vf_coef,
            max_grad_norm=args.max_grad_norm,
            target_kl=args.target_kl,
            # Fine-tuning takes the checkpoint's architecture: only flags given explicitly
            # are checked against it.
            arch=_arch(args, {} if args.init_from else learned_model(args.model).arch),
            init_from=args.init_from,
            exploration=args.exploration,
            epsilon=args.epsilon,
            greedy=args.greedy,
            log_prob=args.log_prob,
            checkpoint_every=args.checkpoint_every,
            init_from_expert=args.init_from_expert,
            expert_episodes=args.expert_episodes,
            expert_epochs=args.expert_epochs,
            expert_lr=args.expert_lr,
            expert_fit=args.expert_fit,
            expert_targets=args.expert_targets,
            expert_player=args.expert_player,
            teacher=args.teacher,
            teacher_options=dict(args.teacher_option),
            threads=args.threads,
        )
        result = training.train(config, progress=progress)
    if result.interrupted:
        return 130
    curve = training.read_curve(result.curve_path)
    last = curve[-1] if curve else {}
    comp = last.get("completion_mean", "")
    print(
        f"trained {result.steps} steps: mean completion of the last update's episodes {comp:.3f}"
        if isinstance(comp, float)
        else f"trained {result.steps} steps"
    )
    print(f"model       {result.model_path}")
    print(f"curve       {result.curve_path}")
    for path in result.checkpoints:
        print(f"checkpoint  {path}")
    return 0
