"""mrta.analysis.validate and ``mrta analyze validate``: candidates, seeds, scores, shipping."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from mrta import Allocator
from mrta.analysis import validate as v
from mrta.bench.grid import Size, episode_seed
from mrta.cli import main
from mrta.rl.checkpoint import load_checkpoint, model_checkpoint, save_checkpoint
from mrta.scenario import Scenario
from mrta_plugins.capam.network import CapAMNet

torch.set_num_threads(1)


def _tiny(path: Path, seed: int, steps: int) -> Path:
    torch.manual_seed(seed)
    return save_checkpoint(path, model_checkpoint(CapAMNet(hidden=8, heads=2), {"steps": steps}))


@pytest.fixture()
def run_folder(tmp_path: Path) -> Path:
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    _tiny(run / "checkpoints" / "step-0000000200.pt", 2, 200)
    _tiny(run / "checkpoints" / "step-0000000100.pt", 1, 100)
    _tiny(run / "model.pt", 3, 300)
    return run


def test_candidates_of_a_run_folder_are_its_milestones_and_model_by_steps(run_folder):
    names = [p.name for p in v.run_candidates([run_folder])]
    assert names == ["step-0000000100.pt", "step-0000000200.pt", "model.pt"]
    # A file named again is played once; a model.pt at a milestone's steps is that milestone.
    again = v.run_candidates([run_folder, run_folder / "model.pt"])
    assert [p.name for p in again] == names
    _tiny(run_folder / "model.pt", 3, 200)
    assert [p.name for p in v.run_candidates([run_folder])] == names[:2]
    # Another run's model.pt at the same steps is another candidate, not a duplicate.
    other = _tiny(run_folder.parent / "other" / "model.pt", 4, 200)
    both = v.run_candidates([run_folder, other])
    assert [p.name for p in both] == [*names[:2], "model.pt"] and both[-1] == other


def test_bad_candidates_are_named(tmp_path):
    with pytest.raises(ValueError, match="neither a checkpoint file nor a folder"):
        v.run_candidates([tmp_path / "missing.pt"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="holds no"):
        v.run_candidates([tmp_path / "empty"])
    with pytest.raises(ValueError, match="none given"):
        v.validate([])


@pytest.mark.parametrize("seed", [0, 99, -1, True])
def test_test_seeds_are_refused(seed):
    with pytest.raises(ValueError, match="seed"):
        v.check_seed(seed, 10)
    with pytest.raises(ValueError, match="count"):
        v.check_seed(10_000, 0)


def test_groups_follow_the_suites_and_refuse_foreign_sizes():
    groups = v.groups_of(["paper", "faults"], [Size(50, 6)])
    assert [g.label for g in groups] == ["paper/50x6", "faults/50x6"]
    assert len(v.groups_of(["dynamic"])) == 4
    with pytest.raises(ValueError, match="50x12 is not a size of suite 'faults'"):
        v.groups_of(["faults"], [Size(50, 12)])
    with pytest.raises(ValueError, match="suite"):
        v.groups_of(["nope"])


def test_validation_scenarios_are_the_suites_with_validation_seeds():
    jobs = v.validation_jobs(v.groups_of(["faults"], [Size(50, 6)]), 2, 10_000)
    (_g0, (name0, data0, ep0)), (_, (name1, _, _)) = jobs
    assert (name0, name1) == ("scenario_50_6_10000", "scenario_50_6_10001")
    assert ep0 == episode_seed(Size(50, 6), 10_000)
    scenario = Scenario.from_dict(data0)
    assert scenario.failure is not None  # the faults suite's generator settings


def test_scores_are_the_allocators_own_episodes(run_folder):
    paths = v.run_candidates([run_folder])[:2]
    result = v.validate(
        paths, suites=["faults"], sizes=[Size(50, 6)], count=2, workers=1, progress=False
    )
    assert [c.steps for c in result.candidates] == [100, 200]
    jobs = v.validation_jobs(v.groups_of(["faults"], [Size(50, 6)]), 2, v.SEED)
    for c, path in zip(result.candidates, paths, strict=True):
        direct = [
            Allocator("capam", checkpoint=str(path))
            .run(Scenario.from_dict(d), seed=ep)
            .completion_rate
            for _, (_, d, ep) in jobs
        ]
        expert = [
            Allocator("bigmrta").run(Scenario.from_dict(d), seed=ep).completion_rate
            for _, (_, d, ep) in jobs
        ]
        assert c.completion == pytest.approx(np.mean(direct))
        assert c.groups["faults/50x6"]["completion"] == pytest.approx(np.mean(direct))
        assert c.diff == pytest.approx(100 * (np.mean(direct) - np.mean(expert)))
        assert result.reference_completion["all"] == pytest.approx(np.mean(expert))
    assert result.best in result.candidates
    assert result.best.completion == max(c.completion for c in result.candidates)
    assert len(result.rows) == 2 * 3
    assert "| bigmrta |" in result.table()
    diffs = result.diff_table().splitlines()
    assert diffs[0] == "| checkpoint | steps | faults/50x6 | all |" and len(diffs) == 2 + 2
    for c, line in zip(result.candidates, diffs[2:], strict=True):
        g = c.groups["faults/50x6"]
        shown = f"{g['diff']:+.2f}"
        assert line.split(" | ")[2] == (f"**{shown}**" if g["t_pvalue"] < 0.05 else shown)
    assert result.report().startswith(result.table()) and diffs[-1] in result.report()


def test_cli_writes_everything_and_ships_the_best(run_folder, tmp_path, capsys):
    out, shipped = tmp_path / "val", tmp_path / "models" / "default.pt"
    shipped.parent.mkdir()
    code = main(
        [
            "analyze",
            "validate",
            "--checkpoints",
            str(run_folder),
            "--suites",
            "paper",
            "--sizes",
            "50x6",
            "--count",
            "2",
            "--workers",
            "1",
            "--out",
            str(out),
            "--ship",
            str(shipped),
            "--no-progress",
        ]
    )
    assert code == 0
    summary = json.loads((out / "validation.json").read_text())
    assert len(summary["candidates"]) == 3
    best = summary["best"]
    assert best in {c["checkpoint"] for c in summary["candidates"]}
    assert (out / "validation.png").stat().st_size > 0
    assert (out / "validation.csv").read_text().count("\n") == 1 + 4 * 2
    c = load_checkpoint(shipped)
    assert c.resume is None and not c.tensors
    assert c.weights.keys() == load_checkpoint(best).weights.keys()
    assert all(torch.equal(c.weights[k], load_checkpoint(best).weights[k]) for k in c.weights)
    assert "best:" in capsys.readouterr().out


def test_cli_refuses_test_seeds_before_playing(run_folder, tmp_path, capsys):
    code = main(
        [
            "analyze",
            "validate",
            "--checkpoints",
            str(run_folder),
            "--seed",
            "0",
            "--out",
            str(tmp_path / "never"),
        ]
    )
    assert code != 0
    assert "seed: 0 must be an integer >= 100" in capsys.readouterr().err
    assert not (tmp_path / "never").exists()


def test_the_difference_table_marks_significant_groups():
    groups = {
        "paper/50x6": {"completion": 0.7, "diff": 1.234, "t_pvalue": 0.01},
        "paper/50x12": {"completion": 0.9, "diff": -0.2, "t_pvalue": 0.4},
    }
    c = v.Candidate("runs/x/model.pt", 5, 0.8, 0.517, 0.04, 0.05, groups)
    result = v.Validation("bigcam", "bigmrta", 10_000, 3, list(groups), {}, [c], [])
    assert (
        result.diff_table().splitlines()[-1] == "| model.pt | 5 | **+1.23** | -0.20 | **+0.52** |"
    )


def _no_play(*args, **kwargs):
    raise AssertionError("an episode was played although the cache holds it")


def test_the_cache_replays_nothing_it_holds_and_knows_a_milestone_by_its_bytes(
    run_folder, tmp_path, monkeypatch
):
    import shutil

    from mrta.bench import runner

    paths = v.run_candidates([run_folder])
    cache = tmp_path / "cache" / "episodes.csv"
    kwargs = dict(suites=["faults"], sizes=[Size(50, 6)], count=2, workers=1, progress=False)
    first = v.validate(paths[:2], cache=cache, **kwargs)
    lines = cache.read_text().splitlines()
    assert tuple(lines[0].split(",")) == v.CACHE_COLUMNS
    assert len(lines) == 1 + 3 * 2  # the reference and two candidates, two episodes each
    assert len(v.EpisodeCache(cache)) == 3 * 2

    copy = tmp_path / "elsewhere.pt"
    shutil.copyfile(paths[1], copy)
    with monkeypatch.context() as m:
        m.setattr(runner, "execute", _no_play)
        again = v.validate([paths[0], copy], cache=cache, **kwargs)
    assert [c.completion for c in again.candidates] == [c.completion for c in first.candidates]
    assert again.reference_completion == first.reference_completion
    assert [r["completion_rate"] for r in again.rows] == [r["completion_rate"] for r in first.rows]

    # a new milestone is played (two episodes), and only it; its episodes join the cache
    third = v.validate(paths, cache=cache, **kwargs)
    assert len(v.EpisodeCache(cache)) == 4 * 2
    alone = v.validate(paths[2:], **kwargs)
    assert third.candidates[2].completion == alone.candidates[0].completion


def test_the_cache_keeps_scenarios_apart(run_folder, tmp_path, monkeypatch):
    from mrta.bench import runner

    paths = v.run_candidates([run_folder])[:1]
    cache = tmp_path / "episodes.csv"
    kwargs = dict(sizes=[Size(50, 6)], count=1, workers=1, progress=False, cache=cache)
    v.validate(paths, suites=["faults"], **kwargs)
    played = []
    real = runner.execute

    def counting(jobs, **options):
        played.extend(jobs)
        return real(jobs, **options)

    monkeypatch.setattr(runner, "execute", counting)
    v.validate(paths, suites=["paper"], **kwargs)  # another group: nothing cached
    assert len(played) == 2
    v.validate(paths, suites=["faults"], seed=v.SEED + 1, **kwargs)  # another seed
    assert len(played) == 4


@pytest.mark.parametrize(
    "text, problem",
    [
        ("size,scenario\n", "is not a validation episode cache"),
        (",".join(v.CACHE_COLUMNS) + "\na,b\n", "line 2 has 2 fields"),
        (
            ",".join(v.CACHE_COLUMNS) + "\n" + "x," * (len(v.CACHE_COLUMNS) - 1) + "1.5\n",
            "line 2: completion_rate",
        ),
    ],
)
def test_a_bad_cache_is_refused_before_playing(run_folder, tmp_path, capsys, text, problem):
    cache = tmp_path / "episodes.csv"
    cache.write_text(text)
    with pytest.raises(ValueError, match=problem):
        v.EpisodeCache(cache)
    args = ["analyze", "validate", "--checkpoints", str(run_folder), "--cache", str(cache)]
    args += ["--out", str(tmp_path / "never"), "--no-progress"]
    code = main(args)
    assert code != 0
    err = capsys.readouterr().err
    assert str(cache) in err and problem in err
    assert not (tmp_path / "never").exists()
    assert cache.read_text() == text  # nothing lost


def test_a_new_shipped_model_voids_only_the_episodes_that_may_read_it(
    run_folder, tmp_path, monkeypatch
):
    from mrta.bench import runner

    paths = v.run_candidates([run_folder])[:1]
    cache = tmp_path / "episodes.csv"
    kwargs = dict(suites=["faults"], sizes=[Size(50, 6)], count=1, workers=1, progress=False)
    v.validate(paths, cache=cache, **kwargs)
    v.validate(paths, reference="capam", cache=cache, **kwargs)  # the shipped CapAM
    assert not v.may_load_a_shipped_model("bigmrta") and v.may_load_a_shipped_model("capam")
    played = []
    real = runner.execute

    def counting(jobs, **options):
        played.extend(job.allocator for job in jobs)
        return real(jobs, **options)

    monkeypatch.setattr(runner, "execute", counting)
    monkeypatch.setattr(v, "shipped_models_digest", lambda: "sha256:another-model")
    v.validate(paths, cache=cache, **kwargs)  # BiG-MRTA and a checkpoint file: still known
    assert played == []
    v.validate(paths, reference="capam", cache=cache, **kwargs)  # may read the new model
    assert played == ["capam"]
    monkeypatch.setattr(v, "cpu_class", lambda: "x86_64/ANOTHER")
    v.validate(paths, cache=cache, **kwargs)  # another CPU may break ties the other way
    assert played == ["capam", "bigmrta", "capam"]


def test_the_cpu_class_names_the_machine_and_its_kernels():
    import platform

    machine, level = v.cpu_class().split("/")
    assert machine == platform.machine() and level


def test_read_episodes_reads_a_validation_csv_and_names_the_columns_a_file_lacks(tmp_path):
    good = tmp_path / "validation.csv"
    good.write_text(",".join(v.EPISODE_COLUMNS) + "\nbigmrta,,,paper/50x6,s0,0.7\n")
    assert v.read_episodes(good) == [
        {
            "allocator": "bigmrta",
            "checkpoint": "",
            "steps": "",
            "group": "paper/50x6",
            "scenario": "s0",
            "completion_rate": "0.7",
        }
    ]
    bad = tmp_path / "other.csv"
    bad.write_text("allocator,group,scenario\nbigmrta,paper/50x6,s0\n")
    with pytest.raises(
        ValueError, match=r"other.csv: not a validation.csv \(missing \['checkpoint'"
    ):
        v.read_episodes(bad)
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(ValueError, match=r"empty\.csv: not a validation\.csv"):
        v.read_episodes(empty)
