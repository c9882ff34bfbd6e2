"""Many training runs: the job (:mod:`.job`), the runner (:mod:`.runner`, in this
process or on Ray through :mod:`.ray_backend`), material libraries (:mod:`.suite`)
and the poster's ablation (:mod:`.ablation`)."""

from .job import Job, run_job
from .runner import run_jobs

__all__ = ["Job", "run_job", "run_jobs"]
