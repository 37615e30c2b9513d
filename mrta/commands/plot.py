"""``mrta plot``: draw an episode's routes (PNG) from its trace, and optionally animate it (GIF)."""

from __future__ import annotations

import argparse
from pathlib import Path

from mrta.commands._options import positive_int


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plot",
        help="draw an episode's routes from a trace (PNG, GIF)",
        description="Draw the depot, the tasks (area by demand, green completed, red failed) "
        "and each robot's route in its own colour, rebuilt from the trace's decisions "
        "(write a trace with: mrta run --trace TRACE.json).",
    )
    p.add_argument("trace", type=Path, help="a trace file (mrta-trace/1)")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="the PNG to write (default: the trace's name with .png)",
    )
    p.add_argument(
        "--animate",
        type=Path,
        default=None,
        metavar="GIF",
        help="also write an animation over time to this GIF",
    )
    p.add_argument(
        "--frames", type=positive_int, default=80, help="frames of the animation (default 80)"
    )
    p.add_argument(
        "--fps",
        type=positive_int,
        default=10,
        help="frames per second of the animation (default 10)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mrta.episode_plot import animate_routes, plot_routes
    from mrta.files import check_writable
    from mrta.simulate import load_trace

    out = args.out or args.trace.with_suffix(".png")
    source = args.trace.resolve()
    for option, path in (("--out", out), ("--animate", args.animate)):
        if path is None:
            continue
        if check_writable(path) == source:  # fail now, not after drawing
            raise ValueError(f"{option} {path}: is the trace being plotted; choose another file")
    trace = load_trace(args.trace)
    plot_routes(trace, out)
    print(f"wrote {out}")
    if args.animate is not None:
        animate_routes(trace, args.animate, frames=args.frames, fps=args.fps)
        print(f"wrote {args.animate}")
    return 0
