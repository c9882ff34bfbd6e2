"""The Ray back end on a two-node cluster on this machine (1 CPU per node, loopback only).

``ray start`` cannot keep a second node on loopback (Ray 2.60 turns
``--node-ip-address 127.0.0.1`` into the machine's address and binds its servers
to every interface for any other address), so the two nodes are started by
Ray's own ``ray.cluster_utils.Cluster`` with ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``
in force: both raylets at 127.0.0.1, each its own node with its own object
store and workers, and the driver joins them by address like any cluster.
"""

from __future__ import annotations

import pytest

from optional import require

require("ray", extra="cluster")

import neubtf_mi  # noqa: E402

neubtf_mi.set_variant()

from neubtf_mi.jobs import ray_backend  # noqa: E402
from neubtf_mi.jobs.job import Job  # noqa: E402
from neubtf_mi.jobs.runner import run_jobs  # noqa: E402

from helpers import same_weights  # noqa: E402
from ray_sockets import loopback_violations  # noqa: E402

#: Every test needs a two-node Ray cluster, started once for the module.
pytestmark = pytest.mark.slow

ray = ray_backend.import_ray(loopback=True)


@pytest.fixture(scope="module")
def cluster():
    from ray.cluster_utils import Cluster
    c = Cluster(initialize_head=True, head_node_args={
        "num_cpus": 1, "include_dashboard": False, "object_store_memory": 100 << 20})
    try:
        c.add_node(num_cpus=1, object_store_memory=100 << 20)
        c.wait_for_nodes()
        ray_backend.connect(c.address)       # the driver, as `--ray 127.0.0.1:PORT` does
        yield c
    finally:
        ray.shutdown()
        c.shutdown()


def test_jobs_land_on_both_nodes(cluster, suite, tmp_path):
    nodes = ray_backend.job_nodes(ray)
    assert len(nodes) == 2
    jobs = [Job.make(suite / m, tmp_path / "w" / f"{m}-{c}.npz", c, steps=60, batch_size=512)
            for m in ("alpha", "beta") for c in (1,)]
    rows = run_jobs(jobs, ray=cluster.address, progress=False, log=lambda _: None)
    assert [r["status"] for r in rows] == ["trained", "trained"]
    assert {r["where"]["node_id"] for r in rows} == {n["NodeID"] for n in nodes}
    assert loopback_violations() == []
    # The same job in this process at one thread: the same bits.
    ref = Job.make(suite / "beta", tmp_path / "ref.npz", 1, steps=60, batch_size=512, threads=1)
    assert run_jobs([ref], progress=False, log=lambda _: None)[0]["status"] == "trained"
    assert same_weights(rows[1]["output"], ref.output)


def test_storage_check_names_the_nodes_that_miss_files(cluster, tmp_path):
    probe = tmp_path / "probe"
    probe.write_text("this driver's token")
    nodes = ray_backend.job_nodes(ray)
    ray_backend.check_storage(ray, nodes, [(str(probe), "this driver's token")], [])
    # A node that reads another file at the same path (its own local disk) is refused:
    with pytest.raises(ray_backend.StorageError, match=r"node 127\.0\.0\.1 .*is another folder"):
        ray_backend.check_storage(ray, nodes, [(str(probe), "another token")], [])
    with pytest.raises(ray_backend.StorageError, match="dataset /nowhere/ds is not there"):
        ray_backend.check_storage(ray, nodes, [], ["/nowhere/ds"])


def test_a_node_without_the_output_folder_fails_the_job_by_name(cluster, suite, tmp_path):
    # What a task does on a node that joined after the check: its probe is missing.
    job = Job.make(suite / "alpha", tmp_path / "w" / "late.npz", 1, steps=5, batch_size=256)
    row = ray.get(ray.remote(ray_backend._job_task).options(num_cpus=1).remote(
        job.to_dict(), (str(tmp_path / "w" / ".neubtf-storage-probe-x"), "x")))
    assert row["status"] == "failed" and "StorageError" in row["error"]
    assert "does not see the job's files" in row["error"] and not (tmp_path / "w" / "late.npz").exists()
