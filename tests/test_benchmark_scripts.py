"""The scripts of benchmarks/: each run on tiny inputs, writing its files."""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def load(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_decision_time_runs_each_incentive_allocator_once_per_matcher(tmp_path, capsys):
    bench = load("decision_time")
    assert (
        bench.main(
            [
                "--sizes",
                "20/3",
                "--scenarios",
                "1",
                "--allocators",
                "bigmrta",
                "feasrnd",
                "--matchers",
                "hungarian",
                "scipy",
                "dynamic",
                "--no-simulator",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    with open(tmp_path / "decision_time.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("allocator")]
    labels = {r["allocator"] for r in rows}
    assert labels == {"bigmrta", "bigmrta+scipy", "bigmrta+dynamic", "feasrnd"}
    assert "| bigmrta+dynamic | 20 | 3 |" in printed
    for r in rows:
        assert float(r["total_per_episode_s"]) > 0
    assert (tmp_path / "decision_time.png").stat().st_size > 0


def test_decision_time_rejects_bad_arguments():
    bench = load("decision_time")
    with pytest.raises(SystemExit):
        bench.main(["--sizes", "20/0"])
    with pytest.raises(SystemExit):
        bench.main(["--scenarios", "0"])


def test_decision_time_plot_draws_each_paper_figure_once_beside_the_axes(tmp_path, monkeypatch):
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    bench = load("decision_time")

    def refuse(*args, **kwargs):
        raise AssertionError("write_plot must not switch matplotlib's backend")

    monkeypatch.setattr(matplotlib, "use", refuse)
    saved = []
    real_savefig = Figure.savefig

    def keep(fig, *args, **kwargs):
        saved.append(fig)
        return real_savefig(fig, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", keep)
    stats = [
        {
            "allocator": name,
            "n_tasks": n_t,
            "n_robots": n_r,
            "median_decision_s": 1e-3 * (k + 1),
            "mean_decision_s": 1.2e-3 * (k + 1),
            "paper_decision_s": bench.paper_figures.table_i(n_t, n_r, name.split("+")[0])[1],
        }
        for k, name in enumerate(["bigcam", "bigcam-nearest", "bigmrta", "bigmrta+scipy"])
        for n_t, n_r in ((50, 6), (100, 12))
    ]
    bench.write_plot(tmp_path / "decision_time.png", stats, "test")
    (fig,) = saved
    (ax,) = fig.axes
    paper = [line.get_label() for line in ax.get_lines() if "paper" in line.get_label()]
    assert paper == ["paper's bigcam (for bigcam, bigcam-nearest)", "bigmrta (paper)"]
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    (legend,) = fig.legends
    assert not legend.get_window_extent(renderer).overlaps(ax.get_window_extent(renderer))
    assert (tmp_path / "decision_time.png").stat().st_size > 0


def test_suite_boxplots_draws_one_row_per_suite_from_several_folders(tmp_path, capsys):
    from mrta.bench.results import write_rows
    from mrta.bench.runner import CSV_COLUMNS

    boxes = load("suite_boxplots")

    def rows(allocator, sizes):
        return [
            {c: 0 for c in CSV_COLUMNS}
            | {
                "plugins": "",
                "size": size,
                "scenario": f"s{k}",
                "allocator": allocator,
                "status": "ok",
            }
            | {"completion_rate": 0.5 + 0.01 * k, "n_tasks": 50, "n_robots": 6}
            for size in sizes
            for k in range(5)
        ]

    for name, allocator, sizes in [
        ("base", "bigmrta", ["50x6", "100x12"]),
        ("learned", "capam", ["50x6", "100x12"]),
        ("other", "feasrnd", ["50x6"]),
    ]:
        (tmp_path / name).mkdir()
        write_rows(tmp_path / name / "results.csv", rows(allocator, sizes))
    out = tmp_path / "boxes.png"
    items = [f"faults={tmp_path / 'base'},{tmp_path / 'learned'}", f"dynamic={tmp_path / 'other'}"]
    fig = boxes.figure([(s, boxes.suite_rows(f)) for s, f in map(boxes.parse_item, items)])
    panels = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in panels] == ["faults: 50x6", "faults: 100x12", "dynamic: 50x6"]
    # Every allocator of any suite gets a box in every panel (empty where it did not play).
    assert [t.get_text() for t in panels[0].get_xticklabels()] == ["BiG-MRTA", "CapAM", "Feas-Rnd"]
    assert boxes.main([*items, "--out", str(out)]) == 0
    assert out.stat().st_size > 0 and "wrote" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        boxes.main(["faults", "--out", str(out)])
    with pytest.raises(ValueError, match=r"holds no results\.csv"):
        boxes.suite_rows([tmp_path])


def _validation_csv(path: Path, episodes: list[tuple[str, str, str, str, float]]) -> Path:
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(
            ["allocator", "checkpoint", "steps", "group", "scenario", "completion_rate"]
        )
        for allocator, checkpoint, steps, group, rate in episodes:
            for k, scenario in enumerate(("s0", "s1", "s2")):
                writer.writerow([allocator, checkpoint, steps, group, scenario, rate + 0.01 * k])
    return path


def test_validation_trend_pairs_each_file_with_its_own_reference(tmp_path, capsys):
    bench = load("validation_trend")
    early = _validation_csv(
        tmp_path / "a.csv",
        [
            ("bigmrta", "", "", "paper/50x6", 0.70),
            ("bigmrta", "", "", "paper/50x12", 0.90),
            ("bigcam", "run/step-100.pt", "100", "paper/50x6", 0.69),
            ("bigcam", "run/step-100.pt", "100", "paper/50x12", 0.90),
            ("bigcam", "old/shipped.pt", "7", "paper/50x6", 0.10),
        ],
    )
    late = _validation_csv(
        tmp_path / "b.csv",
        [
            ("bigmrta", "", "", "paper/50x6", 0.60),  # another reference: paired in-file
            ("bigcam", "run/step-200.pt", "200", "paper/50x6", 0.63),
            ("bigcam", "copy/step-100.pt", "100", "paper/50x6", 0.0),  # later file: ignored
        ],
    )
    runs = bench.read_runs([early, late], "bigmrta", exclude=["shipped"])
    assert sorted(runs) == [100, 200] and runs[100][0] == "run/step-100.pt"
    groups, points = bench.trend(runs)
    assert groups == ["paper/50x6"]  # the group both checkpoints were played on
    assert [p.steps for p in points] == [100, 200] and [p.n for p in points] == [3, 3]
    assert points[0].diff == pytest.approx(-1.0) and points[1].diff == pytest.approx(3.0)
    assert points[1].half_width == pytest.approx(0.0, abs=1e-9)  # equal differences
    with pytest.raises(ValueError, match=r"step-200.pt \(200 steps\) was not played on"):
        bench.trend(runs, ["paper/50x12"])
    assert bench.main([str(early), str(late), "--out", str(tmp_path / "t.png")]) == 0
    printed = capsys.readouterr().out
    assert "| 7 | shipped.pt | 3 | -60.00 |" in printed and (tmp_path / "t.png").stat().st_size
    assert bench.main([str(early), "--reference", "capam"]) == 2
    assert "holds no episodes of the reference 'capam'" in capsys.readouterr().err
    # --start: the model the run started from, whose file records its own run's steps, at 0
    started = bench.read_runs([early, late], "bigmrta", start="shipped")
    assert sorted(started) == [0, 100, 200] and started[0][0] == "old/shipped.pt"
    assert bench.main([str(early), "--start", "nowhere"]) == 2
    assert "--start 'nowhere': no checkpoint's path contains it" in capsys.readouterr().err


def test_trip_stats_counts_trips_returns_and_waits_from_a_trace():
    bench = load("trip_stats")
    trace = [
        {"time": 0.0, "robot": 0, "action": 3, "delivered": 2, "arrival": 10.0},
        {"time": 0.0, "robot": 1, "action": 0, "delivered": 0, "arrival": 0.0},  # a wait
        {"time": 10.0, "robot": 0, "action": 5, "delivered": 4, "arrival": 40.0},
        {"time": 40.0, "robot": 0, "action": 0, "delivered": 0, "arrival": 60.0},  # a return
        {"time": 60.0, "robot": 0, "action": 0, "delivered": 0, "arrival": 60.0},  # a wait
    ]
    # nodes 0..5: the depot at the origin, the box's side 10; task 3 to task 5 is 5 apart
    nodes = np.array([[0, 0], [10, 0], [0, 10], [3, 0], [9, 9], [0, 4]], dtype=float)
    assert bench.trip_stats(trace, nodes) == {
        "task_trips": 2.0,
        "task_leg_s": 20.0,
        "delivered_per_trip": 3.0,
        "returns": 1.0,
        "waits": 2.0,
        "tasks_per_tour": 2.0,
        "hop_per_side": 0.5,
    }
    # two robots' tours interleaved: each counts its own tasks
    mixed = [
        {"time": 0.0, "robot": 0, "action": 1, "delivered": 1, "arrival": 1.0},
        {"time": 0.0, "robot": 1, "action": 2, "delivered": 1, "arrival": 1.0},
        {"time": 1.0, "robot": 0, "action": 4, "delivered": 1, "arrival": 2.0},
        {"time": 1.0, "robot": 1, "action": 0, "delivered": 0, "arrival": 2.0},
        {"time": 2.0, "robot": 0, "action": 3, "delivered": 1, "arrival": 3.0},
    ]
    assert bench.trip_stats(mixed, nodes)["tasks_per_tour"] == 2.0  # tours of 3 and 1 tasks
    assert bench.trip_stats([], nodes)["task_leg_s"] == 0.0
    assert bench.trip_stats([], nodes)["hop_per_side"] == 0.0


def test_trip_stats_plays_each_allocator_on_the_same_scenarios(tmp_path, capsys):
    bench = load("trip_stats")
    out = tmp_path / "trips.csv"
    argv = ["--sizes", "20x3", "--count", "2", "--allocators", "bigmrta", "feasrnd"]
    assert bench.main([*argv, "--no-progress", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["allocator"], r["seed"]) for r in rows] == [
        ("bigmrta", "10000"),
        ("feasrnd", "10000"),
        ("bigmrta", "10001"),
        ("feasrnd", "10001"),
    ]
    from mrta import Allocator, generate_scenario

    episode = Allocator("bigmrta").run(generate_scenario(20, 3, seed=10001), seed=10001)
    trips = sum(1 for d in episode.decisions if d["action"] != 0)
    assert float(rows[2]["task_trips"]) == trips > 0
    assert float(rows[2]["completion"]) == 100.0 * episode.completion_rate
    assert "| 20x3 | bigmrta |" in printed and "| 20x3 | feasrnd |" in printed


def test_trip_stats_plays_the_scenario_files_of_each_folder(tmp_path, capsys):
    from mrta import Allocator, generate_scenario

    bench = load("trip_stats")
    folder = tmp_path / "held-out"
    folder.mkdir()
    for k in range(2):
        generate_scenario(20, 3, seed=500 + k, name=f"s{k}").save(folder / f"s{k}.json")
    out = tmp_path / "trips.csv"
    argv = ["--files", str(folder), "--allocators", "bigmrta", "--no-progress", "--out", str(out)]
    assert bench.main(argv) == 0
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["size"], r["scenario"]) for r in rows] == [("held-out", "s0"), ("held-out", "s1")]
    episode = Allocator("bigmrta").run(generate_scenario(20, 3, seed=501), seed=10001)
    assert float(rows[1]["completion"]) == 100.0 * episode.completion_rate
    assert "| held-out | bigmrta |" in capsys.readouterr().out
    empty = tmp_path / "empty"
    empty.mkdir()
    assert bench.main(["--files", str(empty), "--allocators", "bigmrta"]) == 2
    assert "holds no scenario file" in capsys.readouterr().err


def test_trip_stats_refuses_test_seeds_and_unknown_allocators():
    bench = load("trip_stats")
    with pytest.raises(SystemExit):
        bench.main(["--seed", "0"])
    with pytest.raises(SystemExit):
        bench.main(["--allocators", "no-such-allocator"])


def test_instance_scales_prints_each_file_and_the_paper_row_per_size(tmp_path, capsys):
    from mrta import generate_scenario

    bench = load("instance_scales")
    slow = generate_scenario(20, 3, seed=1, speed=0.005, deadline=(20.0, 550.0))
    slow.save(tmp_path / "slow.json")
    generate_scenario(20, 3, seed=1).save(tmp_path / "plain.json")
    assert bench.main([str(tmp_path), "--count", "2"]) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = {line.split(" | ")[0].lstrip("| "): line for line in lines[2:]}
    assert set(rows) == {"plain", "slow", "paper's generator (2 seeds)"}  # one size, one row
    values = {k: [float(c) for c in v.strip("| ").split(" | ")[3:]] for k, v in rows.items()}
    # half the speed: twice the trip share; deadlines from 20 s: an earlier first deadline
    assert values["slow"][0] > 1.5 * values["plain"][0]
    assert values["slow"][2] < values["plain"][2]
    assert values["plain"][4] == values["slow"][4] == 0.0
    assert (
        bench.scales(slow)["mapped_speed"]
        < bench.scales(generate_scenario(20, 3, seed=1))["mapped_speed"]
    )
    with pytest.raises(SystemExit):
        bench.main([str(tmp_path / "missing")])
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit):
        bench.main([str(tmp_path / "empty")])


def test_expert_bonus_spans_capam_to_bigmrta(capsys):
    pytest.importorskip("torch")
    bench = load("expert_bonus")
    from mrta import Allocator, generate_scenario, run_episode

    scenario = generate_scenario(20, 3, seed=10_000)
    capam = Allocator("capam").run(scenario).completion_rate
    expert = Allocator("bigmrta").run(scenario).completion_rate
    # No bonus: CapAM's own decisions; a bonus no log-probability gap reaches: BiG-MRTA's.
    for bonus, rate in ((0.0, capam), (1e9, expert)):
        policy = bench.ExpertBonus(bonus)
        assert run_episode(scenario, policy, seed=0).completion_rate == rate
    assert policy.expert_actions == policy.decisions > 0
    assert bench.main(["--bonus", "0", "1e9", "--sizes", "20x3", "--count", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "| bonus, nats | 20x3 | BiG-MRTA's action |"
    assert lines[2].startswith(f"| 0 | {100 * capam:.1f} |")
    assert lines[3] == f"| 1e+09 | {100 * expert:.1f} | 1.000 |"
    with pytest.raises(ValueError, match="bonus"):
        bench.ExpertBonus(-1.0)
    with pytest.raises(SystemExit):
        bench.main(["--sizes", "20x3", "--seed", "0"])


def test_unit_mappings_reads_robots_at_the_paper_speed(capsys):
    torch = pytest.importorskip("torch")
    bench = load("unit_mappings")
    from mrta import Allocator, CollectiveTransport, generate_scenario
    from mrta.features import fleet_scales
    from mrta.nn.inputs import from_state

    scenario = generate_scenario(20, 3, seed=10_000, speed=0.006)
    state = CollectiveTransport().reset(scenario)
    (length, time, demand), (v, _) = bench.speed(state), fleet_scales(scenario)
    assert v * length / time == pytest.approx(bench.PAPER_SPEED)
    shipped = bench.horizon(state)
    assert (length, demand) == (shipped[0], shipped[2])
    # Slow robots: the floor is the speed mapping; the geometric mean lies between the two.
    assert bench.floor(state)[1] == time < shipped[1]
    assert time < bench.geometric(state)[1] < shipped[1]
    # The mapping reaches what the network reads: deadlines are times, positions lengths.
    plain = from_state(state, units="scenario").task_features[0]
    with bench.mapped("speed"):
        faster = from_state(state, units="scenario").task_features[0]
    assert torch.equal(plain[:, :2], faster[:, :2])
    assert torch.allclose(faster[:, 2] * shipped[1], plain[:, 2] * time)
    with bench.mapped("horizon"):
        shipped_rate = Allocator("capam", units="scenario").run(scenario).completion_rate
    with pytest.raises(ValueError, match="mapping"), bench.mapped("nope"):
        pass
    args = ["--sizes", "20x3", "--count", "1", "--speed", "0.006", "--mappings", "horizon"]
    assert bench.main(args) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "| allocator | 20x3 |"
    assert lines[-1] == f"| CapAM, times by horizon | {100 * shipped_rate:.1f} |"
    bigmrta = Allocator("bigmrta").run(scenario).completion_rate
    assert lines[2] == f"| BiG-MRTA | {100 * bigmrta:.1f} |"
    for bad in (["--sizes", "20x3", "--seed", "0"], ["--sizes", "20x3", "--speed", "-1"]):
        with pytest.raises(SystemExit):
            bench.main(bad)


def test_validation_pair_compares_two_checkpoints_on_the_scenarios_all_three_played(
    tmp_path, capsys
):
    bench = load("validation_pair")
    path = _validation_csv(
        tmp_path / "v.csv",
        [
            ("bigmrta", "", "", "paper/50x6", 0.70),
            ("bigmrta", "", "", "dynamic/50x6", 0.50),
            ("bigcam", "run/step-100.pt", "100", "paper/50x6", 0.75),
            ("bigcam", "run/step-100.pt", "100", "dynamic/50x6", 0.60),
            ("bigcam", "run/step-200.pt", "200", "paper/50x6", 0.74),
            ("bigcam", "run/step-200.pt", "200", "dynamic/50x6", 0.63),
            ("bigcam", "run/step-200.pt", "200", "faults/50x6", 0.99),  # old lacks it: unused
        ],
    )
    assert sorted(["dynamic/100x12", "paper/100x12", "dynamic/50x6"], key=bench._group_order) == [
        "paper/100x12",
        "dynamic/50x6",
        "dynamic/100x12",
    ]
    ref, candidates = bench.read(path, "bigmrta")
    _, new = bench.pick(candidates, "200")
    _, old = bench.pick(candidates, "step-100")
    body = bench.rows(ref, old, new)
    assert [row[0] for row in body] == [
        "paper/50x6",
        "dynamic/50x6",
        "**paper**",
        "**suites**",
        "**all**",
    ]
    assert body[0][1:6] == ["3", "71.00", "76.00", "75.00", "+4.00"]
    assert body[1][7] == "+3.00" and body[-1][1] == "6" and body[-1][7] == "+1.00"
    assert bench.main([str(path), "--candidate", "200", "--against", "100"]) == 0
    assert "| **all** | 6 |" in capsys.readouterr().out
    assert bench.main([str(path), "--candidate", "step", "--against", "100"]) == 2
    assert "2 checkpoints match 'step'" in capsys.readouterr().err
    assert bench.main([str(path), "--candidate", "200", "--against", "200"]) == 2
    assert "both name run/step-200.pt" in capsys.readouterr().err


def test_anchored_distil_fits_both_parts_and_keeps_the_metadata(tmp_path, capsys):
    import json

    import torch

    from mrta.rl.checkpoint import load_checkpoint, trained_units

    bench = load("anchored_distil")
    source = Path("plugins/capam/models/default.pt")
    mix = {"entries": [{"n_tasks": 8, "n_robots": 2, "weight": 1, "name": "tiny"}]}
    # deadlines along routes: BiG-MRTA's matching leaves a robot without a task at times (it
    # waits at the depot: a depot choice of the teacher)
    routes = {"area": 500.0, "speed": 1.0, "capacity": 200, "range": 3500.0}
    routes |= {"demand": [10, 26], "route_slack": [0.0, 700.0], "clusters": 3}
    taught_mix = {"entries": [{"n_tasks": 12, "n_robots": 3, "weight": 1, "generator": routes}]}
    (tmp_path / "teach.json").write_text(json.dumps(taught_mix))
    (tmp_path / "keep.json").write_text(json.dumps(mix))
    out = tmp_path / "anchored.pt"
    argv = [str(source), "--teach", str(tmp_path / "teach.json"), "--keep"]
    argv += [str(tmp_path / "keep.json"), "--teach-episodes", "3", "--keep-episodes", "2"]
    argv += ["--epochs", "1", "--threads", "1", "--out", str(out)]
    assert bench.main(argv) == 0
    printed = capsys.readouterr().out
    assert "states of the model's own" in printed and f"wrote {out}" in printed
    before, after = load_checkpoint(source, "capam"), load_checkpoint(out, "capam")
    assert after.arch == before.arch and trained_units(after) == trained_units(before)
    assert after.training["anchored_distil"]["teach_episodes"] == 3
    assert after.training["anchored_distil"]["drop_depot"] is False
    assert any(not torch.equal(before.weights[k], after.weights[k]) for k in before.weights)
    # the parts' episodes stay apart: three taught after two kept
    parts = [
        bench.ExpertData([], np.zeros(2, int), [], np.zeros(2, np.float32), np.array([0, 1]), []),
        bench.ExpertData(
            [], np.zeros(3, int), [], np.zeros(3, np.float32), np.array([0, 0, 2]), []
        ),
    ]
    assert bench.concatenate(parts, "t").episode.tolist() == [0, 1, 2, 2, 4]
    # --drop-depot: the teacher's depot choices are left out of the fit
    dropped = tmp_path / "dropped.pt"
    assert bench.main([*argv[:-1], str(dropped), "--drop-depot"]) == 0
    assert load_checkpoint(dropped, "capam").training["anchored_distil"]["drop_depot"] is True
    taught = int(printed.split(" of bigmrta's")[0].rsplit(" ", 1)[1])
    printed = capsys.readouterr().out
    assert int(printed.split(" of bigmrta's")[0].rsplit(" ", 1)[1]) < taught
    with pytest.raises(SystemExit):
        bench.main([*argv[:-1], str(out)])  # --out exists: refused, nothing overwritten
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    argv[2] = str(bad)
    assert bench.main([*argv[:-1], str(tmp_path / "other.pt")]) == 2
    assert "must be an object with a list of entries" in capsys.readouterr().err
    argv[2] = str(tmp_path / "teach.json")
    # --train-only: the distance head of a graft is fitted, every other weight stays
    headed = tmp_path / "headed.pt"
    assert load("graft").main([str(source), "--arch", "distance_head=1", "--out", str(headed)]) == 0
    argv[0] = str(headed)
    fitted = tmp_path / "fitted.pt"
    assert (
        bench.main([*argv[:-1], str(fitted), "--train-only", "distance_head", "--lr", "1e-2"]) == 0
    )
    start, end = load_checkpoint(headed, "capam").weights, load_checkpoint(fitted, "capam")
    assert end.training["anchored_distil"]["train_only"] == "distance_head"
    moved = {k for k in start if not torch.equal(start[k], end.weights[k])}
    assert moved and moved <= {"distance_head.weight", "distance_head.bias"}
    capsys.readouterr()
    nowhere = [*argv[:-1], str(tmp_path / "none.pt"), "--train-only", "nope"]
    assert bench.main(nowhere) == 2
    assert "no weight starts with 'nope'" in capsys.readouterr().err


def test_graft_adds_the_distance_prior_to_a_trained_model(tmp_path, capsys):
    import torch

    from mrta import Allocator, generate_scenario
    from mrta.rl.checkpoint import load_checkpoint, trained_units

    bench = load("graft")
    source = Path("plugins/capam/models/ppo197k.pt")  # no distance prior
    out = tmp_path / "grafted.pt"
    assert bench.main([str(source), "--arch", "distance_prior=3", "--out", str(out)]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    before, after = load_checkpoint(source, "capam"), load_checkpoint(out, "capam")
    assert after.arch == {**before.arch, "distance_prior": 3}
    assert float(after.weights["distance_gain"]) == 3.0 and after.resume is None
    assert all(torch.equal(before.weights[k], after.weights[k]) for k in before.weights)
    assert trained_units(after) == trained_units(before)
    assert after.training["graft"] == {"from": str(source), "arch": {"distance_prior": 3}}
    scenario = generate_scenario(30, 4, seed=2)
    assert 0 < Allocator("capam", checkpoint=str(out)).run(scenario).completion_rate <= 1
    # refused, naming what: a key that cannot be grafted, one already there, a bad value
    for arch, message in [
        ("prior=expert", "'prior' cannot be added"),
        ("hidden=64", "hidden = 128 already"),
        ("distance_prior=-2", "distance_prior = -2"),
    ]:
        bad = tmp_path / "bad.pt"
        assert bench.main([str(source), "--arch", arch, "--out", str(bad)]) == 2
        assert message in capsys.readouterr().err and not bad.exists()
    with pytest.raises(SystemExit):
        bench.main([str(source), "--arch", "distance_prior=1", "--out", str(out)])  # exists


def test_graft_adds_a_distance_head_that_starts_as_the_model(tmp_path, capsys):
    # distance_head=K on a model with the distance prior: two zero weights added, the same
    # decisions as the model it was grafted on; on a model without the prior: refused.
    import torch

    from mrta import Allocator, generate_scenario
    from mrta.rl.checkpoint import load_checkpoint

    bench = load("graft")
    source = Path("plugins/capam/models/default.pt")  # has distance_prior
    out = tmp_path / "head.pt"
    assert bench.main([str(source), "--arch", "distance_head=1", "--out", str(out)]) == 0
    before, after = load_checkpoint(source, "capam"), load_checkpoint(out, "capam")
    assert after.arch == {**before.arch, "distance_head": 1}
    added = {"distance_head.weight", "distance_head.bias"}
    assert set(after.weights) - set(before.weights) == added
    assert not after.weights["distance_head.weight"].any()
    assert all(torch.equal(before.weights[k], after.weights[k]) for k in before.weights)
    scenario = generate_scenario(40, 5, seed=4)
    plain = Allocator("capam", checkpoint=str(source)).run(scenario)
    headed = Allocator("capam", checkpoint=str(out)).run(scenario)
    assert headed.decisions == plain.decisions
    bad = tmp_path / "bad.pt"
    old = "plugins/capam/models/ppo197k.pt"  # no distance prior
    assert bench.main([old, "--arch", "distance_head=1", "--out", str(bad)]) == 2
    assert "needs distance_prior" in capsys.readouterr().err and not bad.exists()
    # --regraft: a key the network has already, set afresh (the gain restarts at the value)
    assert bench.main([str(source), "--arch", "distance_prior=12", "--out", str(bad)]) == 2
    assert "already" in capsys.readouterr().err and not bad.exists()
    again = tmp_path / "g12.pt"
    argv = [str(source), "--arch", "distance_prior=12", "--regraft", "--out", str(again)]
    assert bench.main(argv) == 0
    restarted = load_checkpoint(again, "capam")
    assert restarted.arch == {**before.arch, "distance_prior": 12}
    assert float(restarted.weights["distance_gain"]) == 12.0
    assert restarted.training["graft"]["regraft"] is True
    kept = [k for k in before.weights if k != "distance_gain"]
    assert all(torch.equal(before.weights[k], restarted.weights[k]) for k in kept)
    assert bench.main([str(source), "--arch", "hidden=64", "--regraft", "--out", str(bad)]) == 2
    assert "already" in capsys.readouterr().err  # only graftable keys are set afresh


def test_graft_adds_the_peer_share_to_a_trained_model(tmp_path):
    # peer_share=B: one weight added (the gain, at B); at B = 0 the graft decides as the model
    # it was grafted on; at B > 0 it plays episodes and takes decisions of its own.
    import torch

    from mrta import Allocator, generate_scenario
    from mrta.rl.checkpoint import load_checkpoint

    bench = load("graft")
    source = Path("plugins/capam/models/dp106k.pt")  # the default before its peer share
    scenario = generate_scenario(40, 5, seed=4)
    plain = Allocator("capam", checkpoint=str(source)).run(scenario)
    runs = {}
    for b in ("0", "1.5"):
        out = tmp_path / f"share{b}.pt"
        assert bench.main([str(source), "--arch", f"peer_share={b}", "--out", str(out)]) == 0
        before, after = load_checkpoint(source, "capam"), load_checkpoint(out, "capam")
        assert after.arch == {**before.arch, "peer_share": float(b)}
        assert set(after.weights) - set(before.weights) == {"peer_gain"}
        assert float(after.weights["peer_gain"]) == float(b)
        assert all(torch.equal(before.weights[k], after.weights[k]) for k in before.weights)
        runs[b] = Allocator("capam", checkpoint=str(out)).run(scenario)
    assert runs["0"].decisions == plain.decisions
    assert runs["1.5"].decisions != plain.decisions
    assert 0.0 < runs["1.5"].completion_rate <= 1.0
    shipped = "plugins/capam/models/default.pt"  # has the peer share since session 28
    bad = tmp_path / "again.pt"
    assert bench.main([shipped, "--arch", "peer_share=1", "--out", str(bad)]) == 2
    assert not bad.exists()


def test_graft_records_a_decision_time_setting(tmp_path, capsys):
    # --decision expert_bonus=G: no weights, the setting in the file's training metadata,
    # read by the CapAM plugin; an unknown key, a bad value or no key at all refused
    import torch

    from mrta.rl.checkpoint import decision_settings, load_checkpoint
    from mrta_plugins.capam.policy import CapAMPolicy

    bench = load("graft")
    source = Path("plugins/capam/models/ppo197k.pt")
    out = tmp_path / "bonus.pt"
    assert bench.main([str(source), "--decision", "expert_bonus=8", "--out", str(out)]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    before, after = load_checkpoint(source, "capam"), load_checkpoint(out, "capam")
    assert after.arch == before.arch and set(after.weights) == set(before.weights)
    assert all(torch.equal(before.weights[k], after.weights[k]) for k in before.weights)
    assert decision_settings(after) == {"expert_bonus": 8.0}
    assert after.training["graft"]["decision"] == {"expert_bonus": 8}
    assert CapAMPolicy(out).expert_bonus == 8.0
    both = tmp_path / "both.pt"  # with an arch key too; the recorded setting kept
    argv = [str(out), "--arch", "distance_prior=3", "--decision", "expert_bonus=2"]
    assert bench.main([*argv, "--out", str(both)]) == 0
    assert decision_settings(load_checkpoint(both, "capam")) == {"expert_bonus": 2.0}
    for bad in (["--decision", "colour=1"], ["--decision", "expert_bonus=-1"], []):
        with contextlib.suppress(SystemExit):
            assert bench.main([str(source), *bad, "--out", str(tmp_path / "no.pt")]) == 2
        assert not (tmp_path / "no.pt").exists()
    known = "(expert_bonus, expert_bonus_min_trip)"
    assert f"'colour' is not a decision-time setting {known}" in capsys.readouterr().err


def test_coordination_plays_incentives_with_and_without_their_matching(tmp_path, capsys):
    from mrta import generate_scenario

    bench = load("coordination")
    folder = tmp_path / "two"
    folder.mkdir()
    scenarios = [generate_scenario(20, 3, seed=s) for s in (1, 2)]
    for k, scenario in enumerate(scenarios):
        scenario.save(folder / f"s{k}.json")
    argv = ["--files", str(folder), "--allocators", "greedy", "feasrnd", "--own-best", "bigmrta"]
    assert bench.main(argv) == 0
    out = capsys.readouterr().out
    rows = [line.split("|")[1:-1] for line in out.splitlines() if line.startswith("| two |")]
    played = {row[1].strip(): row for row in rows if len(row) == 4}
    assert set(played) == {"greedy", "feasrnd", "bigmrta (own best edge)"}
    for row in played.values():
        rate = float(row[2])
        undone = sum(int(n) for n in row[3].split("/"))
        assert undone == round(40 * (1 - rate / 100))  # 2 scenarios x 20 tasks
    matched = [row for row in rows if len(row) == 7]
    assert len(matched) == 1 and matched[0][1].strip() == "bigmrta"
    choices, differ = int(matched[0][2]), int(matched[0][3].split("(")[0])
    assert 0 <= differ <= choices
    assert bench.main(["--files", str(folder), "--own-best", "nope"]) == 2
    assert "nope" in capsys.readouterr().err
