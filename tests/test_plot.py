"""mrta.episode_plot and ``mrta plot``: routes rebuilt from a trace, PNG and GIF written."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from mrta import Allocator, generate_scenario, load_trace
from mrta.cli import main
from mrta.episode_plot import (
    animate_routes,
    completion_times,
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
