"""mrta.episode_plot and ``mrta plot``: routes rebuilt from a trace, PNG and GIF written."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image

from mrta import Allocator, episode_plot, generate_scenario, load_trace
from mrta.cli import main
from mrta.episode_plot import (
    animate_routes,
    completion_times,
    draw_routes,
    plot_routes,
    robot_legs,
    robot_positions,
)


@pytest.fixture(scope="module")
def trace_file(tmp_path_factory):
    scenario = generate_scenario(15, 3, seed=4)
    episode = Allocator("bigmrta").run(scenario)
    return episode.save_trace(tmp_path_factory.mktemp("trace") / "trace.json")


def test_legs_follow_the_decisions(trace_file):
    trace = load_trace(trace_file)
    scenario = trace["scenario"]
    node_xy = scenario.node_xy()
    legs = robot_legs(trace)
    assert len(legs) == scenario.n_robots
    assert sum(len(leg) for leg in legs) == len(trace["decisions"])
    for r, leg in enumerate(legs):
        mine = [rec for rec in trace["decisions"] if rec["robot"] == r]
        assert np.allclose(leg[0, 2:4], scenario.depot) and leg[0, 0] == 0.0  # starts home
        for k, rec in enumerate(mine):
            assert (leg[k, 0], leg[k, 1]) == (rec["time"], rec["arrival"])
            assert np.allclose(leg[k, 4:6], node_xy[rec["action"]])
        # each leg starts where and when the previous one ended
        assert np.allclose(leg[1:, 2:4], leg[:-1, 4:6]) and np.allclose(leg[1:, 0], leg[:-1, 1])
        # the trace runs until every robot is home
        assert np.allclose(leg[-1, 4:6], scenario.depot)


def test_positions_interpolate_along_a_leg(trace_file):
    trace = load_trace(trace_file)
    legs = robot_legs(trace)
    depot = trace["scenario"].depot
    leg = next(row for row in legs[0] if row[1] > row[0] and not np.allclose(row[2:4], row[4:6]))
    t0, t1 = leg[0], leg[1]
    assert np.allclose(robot_positions(legs, t0, depot)[0], leg[2:4])
    assert np.allclose(robot_positions(legs, t1, depot)[0], leg[4:6])
    mid = robot_positions(legs, 0.5 * (t0 + t1), depot)[0]
    assert np.allclose(mid, 0.5 * (leg[2:4] + leg[4:6]))
    assert np.allclose(robot_positions(legs, 0.0, depot), depot)


def test_completion_times_are_last_deliveries(trace_file):
    trace = load_trace(trace_file)
    done = completion_times(trace)
    completed = np.asarray(trace["completed"]) - 1
    assert np.isfinite(done[completed]).all()
    assert np.isnan(np.delete(done, completed)).all()
    assert (done[completed] <= trace["scenario"].deadline[completed] + 1e-9).all()


def test_plot_command_writes_png_and_gif(trace_file, tmp_path, capsys):
    png, gif = tmp_path / "routes.png", tmp_path / "episode.gif"
    assert (
        main(
            [
                "plot",
                str(trace_file),
                "--out",
                str(png),
                "--animate",
                str(gif),
                "--frames",
                "4",
                "--fps",
                "5",
            ]
        )
        == 0
    )
    assert str(png) in capsys.readouterr().out
    with Image.open(png) as image:
        assert image.format == "PNG" and image.size[0] > 300
    with Image.open(gif) as image:
        assert image.format == "GIF" and image.n_frames == 4


def test_plot_default_output_and_bad_trace(trace_file, tmp_path, capsys):
    copy = tmp_path / "t.json"
    copy.write_text(trace_file.read_text())
    assert main(["plot", str(copy)]) == 0 and (tmp_path / "t.png").exists()
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "mrta-trace/1"}')
    assert main(["plot", str(bad)]) == 2
    assert "scenario: missing" in capsys.readouterr().err


def test_many_robots_and_bad_frames(tmp_path):
    episode = Allocator("feasrnd").run(generate_scenario(12, 25, seed=1), seed=2)
    assert plot_routes(episode.to_trace(), tmp_path / "many.png").exists()
    with pytest.raises(ValueError, match="frames"):
        animate_routes(episode.to_trace(), tmp_path / "x.gif", frames=0)


def test_importing_changes_nothing_in_matplotlib_and_files_still_render(tmp_path):
    # A user's backend (here svg, as a notebook's or a GUI's would be) is left alone, pyplot is
    # not imported, and a PNG is still written headless.
    script = (
        "import sys, matplotlib\n"
        "import mrta.episode_plot as ep\n"
        "from mrta import Allocator, generate_scenario\n"
        "assert matplotlib.rcParams['backend'] == 'svg', matplotlib.rcParams['backend']\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
        "trace = Allocator('feasrnd').run(generate_scenario(6, 2, seed=0)).to_trace()\n"
        f"ep.plot_routes(trace, {str(tmp_path / 'r.png')!r})\n"
        "ax = ep.draw_routes(trace)\n"
        "assert ax.figure.canvas.get_default_filetype() == 'png'\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
        "assert matplotlib.rcParams['backend'] == 'svg'\n"
    )
    env = {**os.environ, "MPLBACKEND": "svg"}
    done = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "r.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_draw_routes_draws_on_the_axes_given(trace_file):
    trace = load_trace(trace_file)
    fig = Figure()
    left, right = fig.subplots(1, 2)
    assert draw_routes(trace, ax=right) is right
    assert not left.lines and not left.collections  # the other axes untouched
    moving = sum(1 for leg in robot_legs(trace) if leg.shape[0])
    assert len(right.lines) == moving
    assert right.get_title().startswith("bigmrta: 15 tasks, 3 robots")
    ax = draw_routes(trace)  # no ax: a new figure of its own
    assert ax is not right and ax.figure is not fig and len(ax.lines) == moving


def test_plot_refuses_a_trace_whose_rate_disagrees_with_completed(trace_file, tmp_path, capsys):
    data = json.loads(trace_file.read_text())
    data["completion_rate"] = min(1.0, data["completion_rate"] + 0.2)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    assert main(["plot", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "completion_rate:" in err and "disagrees with completed" in err
    assert not (tmp_path / "bad.png").exists()
    data = json.loads(trace_file.read_text())
    data["completed"] = data["completed"][:1] * 2 + data["completed"][2:]
    bad.write_text(json.dumps(data))
    assert main(["plot", str(bad)]) == 2
    assert "completed: lists a task more than once" in capsys.readouterr().err
    with pytest.raises(ValueError, match="disagrees with completed"):
        plot_routes({**data, "completed": data["completed"][1:]}, tmp_path / "x.png")


def test_plot_checks_its_outputs_before_drawing(trace_file, tmp_path, capsys, monkeypatch):
    def never(*args, **kwargs):
        raise AssertionError("drew before checking the output paths")

    monkeypatch.setattr(episode_plot, "plot_routes", never)
    monkeypatch.setattr(episode_plot, "animate_routes", never)
    if hasattr(os, "mkfifo"):
        os.mkfifo(tmp_path / "pipe.png")
        assert main(["plot", str(trace_file), "--out", str(tmp_path / "pipe.png")]) == 2
        assert "pipe.png: is a FIFO (named pipe), not a regular file" in capsys.readouterr().err
    (tmp_path / "file").write_text("x")
    gif = tmp_path / "file" / "a.gif"
    out = tmp_path / "r.png"
    assert main(["plot", str(trace_file), "--out", str(out), "--animate", str(gif)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "file is a file, not a folder" in err
    assert main(["plot", str(trace_file), "--out", str(trace_file)]) == 2
    assert "is the trace being plotted" in capsys.readouterr().err
    assert load_trace(trace_file)["allocator"] == "bigmrta"  # the trace is intact


def test_plot_through_a_symlink_updates_its_target(trace_file, tmp_path):
    target = tmp_path / "real.png"
    link = tmp_path / "routes.png"
    link.symlink_to(target)
    assert main(["plot", str(trace_file), "--out", str(link)]) == 0
    assert link.is_symlink()
    with Image.open(target) as image:
        assert image.format == "PNG"
