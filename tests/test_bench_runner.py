"""mrta.bench.runner and .results: backends agree, seeds are fixed, the CSV round-trips."""

from __future__ import annotations

import os

import pytest

from mrta.bench.grid import Size, scenario_set
from mrta.bench.results import format_rows, read_rows, write_rows
from mrta.bench.runner import CSV_COLUMNS, TIMING_COLUMNS, Job, JobError, execute, run_job

ALLOCATORS = ("bigmrta", "feasrnd")


@pytest.fixture(scope="module")
def jobs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("scenarios")
    out = []
    for size in (Size(15, 2), Size(15, 4)):
        for ref, scenario in scenario_set(folder, size, 2):
            out += [
                Job(size.label, ref.name, scenario.to_dict(), m, "{}", ref.episode_seed)
                for m in ALLOCATORS
            ]
    return out


def _untimed(rows):
    """Rows sorted by key, timing columns dropped: what must agree across backends."""
    return sorted(
        ({k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows),
        key=lambda r: (r["size"], r["scenario"], r["allocator"]),
    )


@pytest.fixture(scope="module")
def serial_rows(jobs):
    return list(execute(jobs, "serial"))


def test_rows_have_the_csv_columns(serial_rows, jobs):
    assert len(serial_rows) == len(jobs)
    for row, job in zip(serial_rows, jobs, strict=False):
        assert tuple(row) == CSV_COLUMNS
        assert (row["size"], row["scenario"], row["allocator"]) == job.key
        assert 0.0 <= row["completion_rate"] <= 1.0
        assert row["decisions"] >= row["policy_calls"] >= 1
        assert row["episode_seed"] == job.seed


def test_same_seeds_same_rows(serial_rows, jobs):
    assert _untimed(execute(list(reversed(jobs)), "serial")) == _untimed(serial_rows)


def test_feasrnd_depends_on_the_episode_seed(jobs):
    job = next(j for j in jobs if j.allocator == "feasrnd")
    rows = [
        run_job(Job(job.size, job.scenario_name, job.scenario, job.allocator, "{}", seed))
        for seed in range(6)
    ]
    assert len({(r["completion_rate"], r["decisions"]) for r in rows}) > 1


def test_process_backend_agrees_with_serial(serial_rows, jobs):
    assert _untimed(execute(jobs, "process", workers=2)) == _untimed(serial_rows)


@pytest.mark.skipif(
    os.environ.get("MRTA_TEST_RAY", "1") == "0",
    reason="MRTA_TEST_RAY=0: Ray backend test switched off",
)
def test_ray_backend_agrees_with_serial(serial_rows, jobs):
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'mrta[ray]')")
    import logging

    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR)
    try:
        assert _untimed(execute(jobs, "ray")) == _untimed(serial_rows)
        job = jobs[0]
        bad = Job(job.size, job.scenario_name, job.scenario, "bigmrta", '{"alpha": -1}', 0)
        with pytest.raises(JobError, match=r"^allocator 'bigmrta' on scenario_15_2_00000"):
            list(execute([bad], "ray"))
    finally:
        ray.shutdown()


def test_ray_missing_gives_an_install_hint(jobs, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(ValueError, match=r"pip install 'mrta\[ray\]'"):
        execute(jobs[:1], "ray")


def test_bad_backend_options(jobs):
    with pytest.raises(ValueError, match="backend"):
        execute(jobs, "threads")
    with pytest.raises(ValueError, match="workers"):
        execute(jobs, "process", workers=0)
    with pytest.raises(ValueError, match="address"):
        execute(jobs, "process", address="auto")


def test_failing_job_names_allocator_and_scenario(jobs):
    job = jobs[0]
    bad = Job(job.size, job.scenario_name, job.scenario, "bigmrta", '{"alpha": -1}', 0)
    with pytest.raises(JobError, match=r"'bigmrta' on scenario_15_2_00000 \(15x2\).*alpha"):
        run_job(bad)
    with pytest.raises(JobError, match="bigmrta"):
        list(execute([*jobs[:2], bad], "serial"))


def test_csv_round_trip(serial_rows, tmp_path):
    path = write_rows(tmp_path / "results.csv", serial_rows)
    assert read_rows(path) == serial_rows  # floats written with repr read back exactly
    assert path.read_text().splitlines()[0] == ",".join(CSV_COLUMNS)
    assert format_rows(serial_rows) == path.read_text()


@pytest.mark.parametrize(
    "text, match",
    [
        ("a,b\n", "header"),
        (",".join(CSV_COLUMNS) + "\n10x2,10,2,s,bigmrta\n", "line 2: 5 values"),
        (
            ",".join(CSV_COLUMNS) + "\n10x2,10,2,s,bigmrta,nan,1,0.1,0.1,1,3,ok,\n",
            "completion_rate",
        ),
        (",".join(CSV_COLUMNS) + "\n10x2,10,2,s,bigmrta,,1,0.1,0.1,1,3,ok,\n", "completion_rate"),
        (",".join(CSV_COLUMNS) + "\n10x2,10,2,s,bigmrta,0.5,1,0.1,0.1,1,3,done,\n", "status"),
    ],
)
def test_bad_csv_is_refused(tmp_path, text, match):
    path = tmp_path / "results.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        read_rows(path)
