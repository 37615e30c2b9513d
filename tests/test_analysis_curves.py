"""mrta.analysis.curves and ``mrta analyze curves``: a run's curve.csv read, summarised, drawn."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mrta.analysis import curves
from mrta.cli import main

HEADER = (
    "timesteps,updates,episodes,completion_mean,completion_std,episode_length_mean,"
    "policy_loss,value_loss,entropy_loss,approx_kl,clip_fraction,explained_variance,"
    "steps_per_s,update_s,wall_s"
)


def write_run(folder: Path, rows: list[tuple[int, float, float]]) -> Path:
    folder.mkdir(parents=True)
    lines = [HEADER] + [
        f"{steps},{k + 1},{10 * (k + 1)},{completion},0.1,50,0,0,0,0,0,0,500,1.0,{wall}"
        for k, (steps, completion, wall) in enumerate(rows)
    ]
    (folder / "curve.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return folder


def test_a_curve_reads_steps_completion_and_overall_throughput(tmp_path):
    run = write_run(tmp_path / "capam-x", [(100, 0.5, 30.0), (200, 0.6, 32.0), (300, 0.7, 36.0)])
    c = curves.read(run)
    assert c.name == "capam-x" and c.steps.tolist() == [100, 200, 300]
    assert c.completion.tolist() == [0.5, 0.6, 0.7]
    # The first update's wall time holds the warm start: no rate; then 100 steps / 2 s, / 4 s.
    assert math.isnan(c.steps_per_s[0]) and c.steps_per_s[1:].tolist() == [50.0, 25.0]
    s = c.summary()
    assert s["steps"] == 300 and s["updates"] == 3
    assert s["completion_recent"] == pytest.approx(0.6)
    assert s["steps_per_s_median"] == pytest.approx(37.5)
    assert curves.read(run / "curve.csv").name == "capam-x"


def test_moving_average_is_trailing_and_skips_nan():
    values = np.array([1.0, np.nan, 3.0, 5.0])
    assert curves.moving_average(values, 2).tolist() == [1.0, 1.0, 3.0, 4.0]
    assert np.isnan(curves.moving_average(np.array([np.nan]), 3)[0])


def test_a_folder_without_a_curve_is_named(tmp_path):
    with pytest.raises(ValueError, match="holds no training curve"):
        curves.read(tmp_path)


def test_cli_plots_several_runs_and_prints_their_summary(tmp_path, capsys):
    a = write_run(tmp_path / "a", [(100, 0.5, 1.0), (200, 0.55, 2.0)])
    b = write_run(tmp_path / "b", [(50, 0.4, 1.0), (100, 0.45, 3.0), (150, 0.5, 4.0)])
    out = tmp_path / "curves.png"
    assert main(["analyze", "curves", str(a), str(b), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert out.stat().st_size > 0
    assert "a " in text and "b " in text and "wrote" in text
    assert main(["analyze", "curves", str(tmp_path / "missing"), "--out", str(out)]) != 0
    assert "holds no training curve" in capsys.readouterr().err
