"""The job runner in this process (no Ray): failed jobs are rows, finished ones are skipped."""

from __future__ import annotations

import sys

import pytest

import neubtf_mi

neubtf_mi.set_variant()

from neubtf_mi.cli import main  # noqa: E402
from neubtf_mi.jobs.job import Job  # noqa: E402
from neubtf_mi.jobs.runner import run_jobs


def test_failure_is_a_row_and_finished_jobs_are_skipped(suite, tmp_path):
    jobs = [Job.make(suite / "broken", tmp_path / "broken.npz", 1, steps=3, batch_size=256),
            Job.make(suite / "alpha", tmp_path / "alpha.npz", 1, steps=3, batch_size=256)]
    lines = []
    rows = run_jobs(jobs, progress=False, log=lines.append)
    assert [r["status"] for r in rows] == ["failed", "trained"]     # the failure stopped nothing
    assert "broken/meta.json" in rows[0]["error"] and "[broken-1] FAILED" in lines[0]
    stamp = (tmp_path / "alpha.npz").stat().st_mtime_ns
    again = run_jobs(jobs, progress=False, log=lines.append)
    assert [r["status"] for r in again] == ["failed", "done"]
    assert again[1]["psnr_linear"] == rows[1]["psnr_linear"]
    assert (tmp_path / "alpha.npz").stat().st_mtime_ns == stamp
    # Another budget is another run: it is trained, not taken for the finished one.
    more = Job.make(suite / "alpha", tmp_path / "alpha.npz", 1, steps=4, batch_size=256)
    assert run_jobs([more], progress=False, log=lines.append)[0]["status"] == "trained"


def test_a_batch_must_not_repeat_names_or_outputs(suite, tmp_path):
    a = Job.make(suite / "alpha", tmp_path / "a.npz", 1)
    with pytest.raises(ValueError, match="unique"):
        run_jobs([a, a], progress=False)
    b = Job.make(suite / "beta", tmp_path / "a.npz", 1)
    with pytest.raises(ValueError, match="same output file"):
        run_jobs([a, b], progress=False)


def test_ray_option_without_ray_says_how_to_install(suite, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)      # `import ray` now fails
    rc = main(["train-suite", str(suite), "--out", str(tmp_path), "--ray", "--steps", "2",
               "--no-progress"])
    assert rc == 1
    assert "pip install -e '.[cluster]'" in capsys.readouterr().err
    assert not (tmp_path / "weights").exists()


def test_a_dataset_with_nan_fails_its_job(tmp_path):
    import numpy as np
    from helpers import make_dataset
    ds = make_dataset(tmp_path / "nan")
    rgb = np.load(ds / "rgb.npy")
    rgb[0, 0, 0, 0] = np.nan
    np.save(ds / "rgb.npy", rgb)
    (row,) = run_jobs([Job.make(ds, tmp_path / "nan.npz", 1, steps=2, batch_size=256)],
                      progress=False, log=lambda _: None)
    assert row["status"] == "failed" and "NaN" in row["error"] and "rgb.npy" in row["error"]


def test_a_job_leaves_the_callers_thread_count_alone(suite, tmp_path):
    import drjit as dr
    before = dr.thread_count()
    job = Job.make(suite / "alpha", tmp_path / "t.npz", 1, steps=2, batch_size=256,
                   threads=1 if before != 1 else 2)
    assert run_jobs([job], progress=False, log=lambda _: None)[0]["status"] == "trained"
    assert dr.thread_count() == before
