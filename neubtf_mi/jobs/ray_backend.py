"""The Ray back end of :func:`~neubtf_mi.jobs.runner.run_jobs`: one Ray task per job.

``pip install -e .[cluster]`` installs Ray (2.60). Where the jobs run:

``address=None`` (``--ray`` with no address)
    a local Ray instance sized to this machine (as many CPUs as this process may
    use), with a small object store (rows are tiny) and no dashboard; it is shut
    down when the jobs end. ``RAY_ADDRESS``, when set, names a cluster instead.
``"auto"``, ``"host:port"``, ``"ray://host:port"``
    an existing cluster (``ray start --head`` / the cluster launcher / KubeRay;
    docs/cluster.md). If this process already called ``ray.init``, that
    connection is used as it is.

Each job is a task with ``num_cpus`` = its Dr.Jit thread count (default 1).
``num_cpus`` is a reservation, not pinning: the task itself sets Dr.Jit's thread
count and the Mitsuba variant (:func:`~neubtf_mi.jobs.runner.run_job`), because
Ray reuses worker processes and both are process-wide. Reusing them is right
(docs/cluster.md, "Measured"): the weights are bit-identical to a fresh process
and the compiled kernels stay warm; ``max_calls=1`` forces a fresh process per
job. A worker that dies mid-job (killed, out of memory, a lost node) is retried
by Ray (``max_retries``) and the retry resumes from the job's checkpoint.

Storage: the tasks read the datasets and write the weights files by path, so on
more than one node every node must see the data and output folders at the same
paths (a shared file system). Before the first job the driver writes a probe
file into every output folder and asks every node that can run jobs to read it
back and to find every dataset; a node that cannot is named in a
:class:`StorageError`. Nodes that join later are checked by each task itself.

Loopback: Ray binds its servers to all interfaces and turns ``127.0.0.1`` into
the machine's network address, except when ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``
is set before Ray is imported; then it uses 127.0.0.1 and binds there only.
``node_ip="127.0.0.1"`` (``--ray-node-ip``, ``NEUBTF_RAY_NODE_IP``) sets that
variable for this process and the Ray processes it starts, so a local instance,
or a driver of a cluster at ``127.0.0.1:port``, talks over loopback only (the
tests run this way). Another address, e.g. ``127.0.0.2``, is used as the node's
address, but Ray still listens on every interface.
"""

from __future__ import annotations

import logging
import os
import sys
import time
import uuid
from pathlib import Path

from .job import Job, failed_row, run_job

#: Object store of a local instance: results are small dicts, weights go to files.
#: The ``neubtf_mi`` package this process runs (shipped to workers with ``ship_code``).
PACKAGE_DIR = Path(__file__).resolve().parents[1]
LOCAL_OBJECT_STORE_BYTES = 200 * 1024 * 1024
NODE_IP_ENV = "NEUBTF_RAY_NODE_IP"
_LOOPBACK_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
INSTALL_HINT = ("the Ray back end needs Ray: pip install -e '.[cluster]' (or pip install "
                "'ray>=2.60,<3'); without --ray the jobs run in this process")


class StorageError(RuntimeError):
    """A node of the cluster does not see the data or output folders."""


def _is_loopback_host(host: str | None) -> bool:
    return host in ("127.0.0.1", "localhost", "::1")


def import_ray(loopback: bool = False):
    """``import ray`` with a message that says how to install it when Ray is not
    installed (an installed Ray that fails to import raises its own error);
    ``loopback``: make Ray keep 127.0.0.1 as the node address (see the module
    docstring)."""
    if loopback:
        if sys.modules.get("ray") is not None:
            from ray._private import ray_constants
            if ray_constants.ENABLE_RAY_CLUSTER:
                raise RuntimeError(
                    "a loopback-only Ray run (node address 127.0.0.1) needs "
                    f"{_LOOPBACK_ENV}=0 before Ray is imported, and Ray is already imported "
                    f"in this process: set {_LOOPBACK_ENV}=0 in the environment")
        os.environ[_LOOPBACK_ENV] = "0"
    try:
        import ray
    except ModuleNotFoundError as exc:
        if exc.name != "ray":          # installed, but something it imports is missing
            raise
        raise RuntimeError(INSTALL_HINT) from None
    return ray


def local_cpus() -> int:
    """CPUs this process may use (its affinity mask), the size of a local instance."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:     # not Linux
        return os.cpu_count() or 1


def connect(address: str | None = None, *, node_ip: str | None = None,
            num_cpus: int | None = None, object_store_memory: int = LOCAL_OBJECT_STORE_BYTES,
            ship_code: bool = True):
    """Connect this process to Ray (see the module docstring); returns ``(ray, owned)``
    where ``owned`` says whether this call started the connection (and should end it).

    ``ship_code``: send this process's ``neubtf_mi`` package to the workers (Ray's
    ``runtime_env`` ``py_modules``), so every node runs the driver's code even
    where another version is installed.
    """
    node_ip = node_ip or os.environ.get(NODE_IP_ENV) or None
    host = (address or os.environ.get("RAY_ADDRESS") or "").split("://")[-1].rsplit(":", 1)[0]
    ray = import_ray(loopback=_is_loopback_host(node_ip) or _is_loopback_host(host))
    if ray.is_initialized():
        return ray, False
    kwargs = {"logging_level": logging.WARNING}
    if ship_code:
        kwargs["runtime_env"] = {"py_modules": [str(PACKAGE_DIR)]}
    if address is None and not os.environ.get("RAY_ADDRESS"):
        kwargs.update(num_cpus=num_cpus or local_cpus(), include_dashboard=False,
                      object_store_memory=object_store_memory)
        if node_ip and not _is_loopback_host(node_ip):
            kwargs["_node_ip_address"] = node_ip
    else:
        if num_cpus is not None:
            raise ValueError("num_cpus sizes a local Ray instance; a cluster has its own "
                             "(ray start --num-cpus)")
        kwargs["address"] = address
    ray.init(**kwargs)
    return ray, True


class RayBackend:
    """Runs jobs as Ray tasks; see the module docstring for ``address`` and ``node_ip``.

    threads
        Dr.Jit threads (= ``num_cpus``) of a job that does not set its own.
    max_retries
        how often Ray reruns a job whose worker died (each rerun resumes from
        the job's checkpoint).
    max_calls
        jobs per worker process before Ray replaces it (0: no limit; 1: a fresh
        process per job).
    ship_code, check_storage
        send the driver's package to the workers (:func:`connect`); check the
        nodes' view of the files before the first job (module docstring).
    """

    def __init__(self, address: str | None = None, *, node_ip: str | None = None,
                 num_cpus: int | None = None, threads: int = 1, max_retries: int = 3,
                 max_calls: int = 0, ship_code: bool = True, check_storage: bool = True):
        if not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads={threads!r}: a job needs at least one thread")
        self.ray, self.owned = connect(address, node_ip=node_ip, num_cpus=num_cpus,
                                       ship_code=ship_code)
        self.threads, self.max_retries, self.max_calls = threads, max_retries, max_calls
        self.check_storage = check_storage

    def run(self, jobs: list[Job]):
        """Submits every job, then yields ``(index, row)`` as they finish."""
        ray = self.ray
        jobs = [j if j.threads else _with_threads(j, self.threads) for j in jobs]
        probes = self._storage_probes(jobs)
        # max_calls belongs to the remote function; .options() refuses it.
        task = ray.remote(max_calls=self.max_calls)(_job_task)
        refs = {}
        try:
            for i, job in enumerate(jobs):
                ref = task.options(num_cpus=job.threads, max_retries=self.max_retries,
                                   name=job.name).remote(
                    job.to_dict(), probes.get(str(Path(job.output).parent)))
                refs[ref] = i
            pending = list(refs)
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                i = refs[ready[0]]
                try:
                    row = ray.get(ready[0])
                except ray.exceptions.RayError as exc:   # the worker died max_retries + 1 times
                    row = {**failed_row(jobs[i], exc), "where": {}}
                if row["status"] == "trained" and not Path(jobs[i].output).is_file():
                    row.update(status="failed", error=(
                        f"{jobs[i].output}: written on node {row['where'].get('node_ip')} but "
                        "not visible here; the output folder must be on storage every node "
                        "shares (docs/cluster.md)"))
                yield i, row
        except BaseException:
            for ref in refs:          # Ctrl-C: stop the workers (checkpoints stay)
                ray.cancel(ref, force=True)
            raise
        finally:
            _remove_probes(probes)

    def _storage_probes(self, jobs) -> dict:
        """Probe files in the output folders; checked on every node when there is more
        than one, or when this process is not on the cluster's only node."""
        probes = {}
        token = uuid.uuid4().hex
        for folder in sorted({str(Path(j.output).parent) for j in jobs}):
            probe = Path(folder) / f".neubtf-storage-probe-{token}"
            probe.parent.mkdir(parents=True, exist_ok=True)
            probe.write_text(token)
            probes[folder] = (str(probe), token)
        nodes = job_nodes(self.ray)
        mine = self.ray.get_runtime_context().get_node_id()
        if not self.check_storage or (len(nodes) == 1 and nodes[0]["NodeID"] == mine):
            return probes
        try:
            # Datasets this process does not see either are the jobs' own failures.
            seen = sorted({j.dataset for j in jobs if (Path(j.dataset) / "meta.json").is_file()})
            check_storage(self.ray, nodes, list(probes.values()), seen)
        except BaseException:
            _remove_probes(probes)
            raise
        return probes

    def close(self) -> None:
        if self.owned and self.ray.is_initialized():
            self.ray.shutdown()


def _with_threads(job: Job, threads: int) -> Job:
    import dataclasses
    return dataclasses.replace(job, threads=threads)


def _remove_probes(probes: dict) -> None:
    for probe, _ in probes.values():
        Path(probe).unlink(missing_ok=True)


def job_nodes(ray) -> list[dict]:
    """The alive nodes that can run a job (at least one CPU)."""
    return [n for n in ray.nodes() if n.get("Alive") and n["Resources"].get("CPU", 0) >= 1]


def storage_problems(probes, datasets) -> list[str]:
    """What this machine does not see: probe files ``(path, token)`` it cannot read
    back, and dataset directories without ``meta.json``."""
    problems = []
    for path, token in probes:
        try:
            seen = Path(path).read_text()
        except OSError:
            seen = None
        if seen != token:
            problems.append(f"output folder {Path(path).parent} "
                            + ("is not there" if seen is None else "is another folder"))
    for d in datasets:
        if not (Path(d) / "meta.json").is_file():
            problems.append(f"dataset {d} is not there")
    return problems


def _where() -> dict:
    """Where a task runs: its Ray node, the ``neubtf_mi`` package it imported, and
    whether the driver's shipped copy is on its path (``py_modules`` land under
    Ray's ``runtime_resources``; on the driver's own machine the driver's working
    directory comes first, with the same files)."""
    import ray

    return {"node_id": ray.get_runtime_context().get_node_id(),
            "node_ip": ray.util.get_node_ip_address(),
            "code": str(PACKAGE_DIR),
            "shipped": any("py_modules_files" in p for p in sys.path)}


def _node_report(probes, datasets) -> dict:
    import socket
    return {**_where(), "host": socket.gethostname(),
            "problems": storage_problems(probes, datasets)}


def check_storage(ray, nodes, probes, datasets, timeout: float = 120.0) -> None:
    """Run :func:`storage_problems` on every node in ``nodes``; raise
    :class:`StorageError` naming the nodes that miss something."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy
    report = ray.remote(_node_report)
    refs = [report.options(num_cpus=0, scheduling_strategy=NodeAffinitySchedulingStrategy(
        n["NodeID"], soft=False)).remote(probes, datasets) for n in nodes]
    try:
        reports = ray.get(refs, timeout=timeout)
    except ray.exceptions.GetTimeoutError:
        raise StorageError(f"could not check within {timeout:.0f} s that every node sees the "
                           "data and output folders; refusing to start (docs/cluster.md)") from None
    bad = [r for r in reports if r["problems"]]
    if bad:
        lines = [f"  node {r['node_ip']} ({r['host']}): " + "; ".join(r["problems"]) for r in bad]
        raise StorageError("these Ray nodes do not see the job's files at the driver's paths:\n"
                           + "\n".join(lines) + "\nOn more than one node, the data and output "
                           "folders must be on storage every node mounts at the same path "
                           "(docs/cluster.md, 'Storage').")


def _job_task(job: dict, probe) -> dict:
    """The Ray task: one job in a (reused) worker process."""
    where = _where()
    problems = storage_problems([probe] if probe else [], [])
    job = Job.from_dict(job)
    if problems:
        err = StorageError(f"node {where['node_ip']} does not see the job's files: "
                           + "; ".join(problems) + " (docs/cluster.md, 'Storage')")
        return {**failed_row(job, err), "where": where}
    t0 = time.perf_counter()
    row = run_job(job, where)
    row["task_s"] = time.perf_counter() - t0
    return row
