"""The Ray back end on a local instance (one per module, loopback only, 2 CPUs).

A small suite through ``neubtf train-suite --ray`` gives the table and the
bit-identical weights of the in-process run; a rerun trains only what is
missing; a worker killed mid-job is retried and resumes from the checkpoint.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time

import pytest

from optional import require

require("ray", extra="cluster")

import neubtf_mi  # noqa: E402

neubtf_mi.set_variant()

from neubtf_mi.jobs import ray_backend  # noqa: E402
from neubtf_mi.train.checkpoint import checkpoint_path  # noqa: E402
from neubtf_mi.jobs.job import Job, run_job, running_path  # noqa: E402
from neubtf_mi.jobs.runner import run_jobs  # noqa: E402
from neubtf_mi.jobs.suite import train_suite  # noqa: E402

from helpers import make_suite, same_weights  # noqa: E402
from ray_sockets import loopback_violations  # noqa: E402

#: Every test needs a Ray instance, started once for the module.
pytestmark = pytest.mark.slow

STEPS = dict(steps=12, batch_size=512)


@pytest.fixture(scope="module")
def ray_local():
    """A local instance started by the back end's own code, shared by the module."""
    ray, owned = ray_backend.connect(node_ip="127.0.0.1", num_cpus=2)
    assert owned
    try:
        yield ray
    finally:
        ray.shutdown()


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    return make_suite(tmp_path_factory.mktemp("raysuite"), beta=False)


@pytest.fixture(scope="module")
def in_process(suite, tmp_path_factory):
    from neubtf_mi.train.recipe import Recipe
    from neubtf_mi.train.trainer import TrainOptions
    out = tmp_path_factory.mktemp("inproc")
    res = train_suite(suite, out, configs=(1, 4), recipe=Recipe(train=TrainOptions(**STEPS)),
                      threads=1,
                      progress=False, log=lambda _: None)
    return out, res


def test_suite_through_ray_cli_matches_in_process(ray_local, suite, in_process, tmp_path):
    from neubtf_mi.cli import main
    ref_dir, ref = in_process
    out = tmp_path / "ray"
    rc = main(["train-suite", str(suite), "--out", str(out), "--config", "1,4", "--ray",
               "--steps", str(STEPS["steps"]), "--set", f"train.batch_size={STEPS['batch_size']}",
               "--no-progress"])
    assert rc == 1                                     # the broken dataset failed ...
    res = json.loads((out / "suite.json").read_text())
    rows = {r["name"]: r for r in res["rows"]}
    assert set(rows) == {r["name"] for r in ref["rows"]} and len(rows) == 4
    for r in ref["rows"]:
        mine = rows[r["name"]]
        assert mine["status"] == r["status"]
        if r["material"] == "broken":                  # ... by name, with its reason
            assert mine["status"] == "failed" and "broken/meta.json" in mine["error"]
            continue
        assert mine["status"] == "trained" and mine["psnr_linear"] == r["psnr_linear"]
        assert mine["where"]["pid"] != os.getpid() and mine["where"]["node_ip"] == "127.0.0.1"
        assert mine["where"]["shipped"]          # the driver's code is on the worker's path
        assert same_weights(mine["output"], r["output"])
    md = (out / "suite.md").read_text()
    assert "| alpha | 4 (sincat) |" in md and "failed: DatasetError" in md
    # The jobs have gone; the instance is still up: all of its sockets are on loopback.
    assert ray_local.is_initialized()
    assert loopback_violations() == []


def test_rerun_trains_only_what_is_missing(ray_local, suite, in_process, tmp_path):
    import shutil
    ref_dir, _ = in_process
    out = tmp_path / "again"
    shutil.copytree(ref_dir / "weights", out / "weights")
    (out / "weights" / "alpha-4.npz").unlink()
    before = {p.name: p.stat().st_mtime_ns for p in (out / "weights").glob("*.npz")}
    from neubtf_mi.train.recipe import Recipe
    from neubtf_mi.train.trainer import TrainOptions
    res = train_suite(suite, out, configs=(1, 4), recipe=Recipe(train=TrainOptions(**STEPS)),
                      threads=1,
                      ray="", progress=False, log=lambda _: None)
    status = {r["name"]: r["status"] for r in res["rows"]}
    assert status == {"alpha-1": "done", "alpha-4": "trained", "broken-1": "failed",
                      "broken-4": "failed"}
    after = {p.name: p.stat().st_mtime_ns for p in (out / "weights").glob("*.npz")}
    assert {k: after[k] for k in before} == before     # finished files untouched
    assert same_weights(out / "weights" / "alpha-4.npz", ref_dir / "weights" / "alpha-4.npz")


def test_killed_worker_is_retried_and_resumes(ray_local, suite, tmp_path):
    job = Job.make(suite / "alpha", tmp_path / "ray" / "kill.npz", 1, steps=400,
                   batch_size=256, checkpoint_every=10, eval_every=400, threads=1)
    killed = []

    def killer():
        ckpt, marker = checkpoint_path(job.output), running_path(job)
        deadline = time.time() + 120
        while time.time() < deadline and not (ckpt.exists() and marker.exists()):
            time.sleep(0.01)
        pid = json.loads(marker.read_text())["pid"]
        assert pid != os.getpid()
        os.kill(pid, signal.SIGKILL)
        killed.append(pid)

    t = threading.Thread(target=killer, daemon=True)
    t.start()
    (row,) = run_jobs([job], ray=True, progress=False, log=lambda _: None)
    t.join(5)
    assert killed, "the job ended before the test could kill its worker"
    assert row["status"] == "trained", row.get("error")
    assert row["where"]["pid"] != killed[0]            # a new worker ...
    assert row["resumed_from"] and row["resumed_from"] >= 10    # ... went on from the checkpoint
    assert not running_path(job).exists() and not checkpoint_path(job.output).exists()
    ref = Job.make(suite / "alpha", tmp_path / "ref" / "kill.npz", 1, steps=400,
                   batch_size=256, eval_every=400, threads=1)
    assert run_job(ref)["status"] == "trained"
    assert same_weights(job.output, ref.output)


def test_ablate_through_ray_gives_the_in_process_run(ray_local, suite, tmp_path):
    from neubtf_mi.cli import main
    from neubtf_mi.jobs.ablation import ABLATION_RECIPE
    # The same run in this process, with the ablation's recipe (the poster's).
    ref = Job.make(suite / "alpha", tmp_path / "ref" / "alpha-1.npz",
                   ABLATION_RECIPE.with_config(1), threads=1, **STEPS)
    assert run_job(ref)["status"] == "trained"
    out = tmp_path / "abl"
    assert main(["ablate", "--suite", str(suite), "--materials", "alpha", "--configs", "1",
                 "--steps", str(STEPS["steps"]), "--set", f"train.batch_size={STEPS['batch_size']}",
                 "--out", str(out), "--no-progress",
                 "--ray", "--job-threads", "1"]) == 0
    res = json.loads((out / "ablation.json").read_text())
    assert res["machine"]["threads"] == 1 and "Ray" in res["machine"]["backend"]
    assert same_weights(out / "weights" / "alpha-1.npz", ref.output)
