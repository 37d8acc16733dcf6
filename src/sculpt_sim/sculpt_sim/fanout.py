"""Independent simulated-cell jobs (evaluation episodes, demonstrations) over Ray workers.

``run_jobs(jobs, factory, workers, address, on_result)``: ``factory()`` makes a worker, a
callable ``job -> result`` that holds its own simulated cell (and policies); each job is
seeded by itself, so which worker runs it changes nothing in its result. One worker and no
address: the jobs run in this process, in order. More workers: a local Ray with that many
CPUs, one actor per worker (one thread each for torch, OpenMP and the MPM: two workers on two
cores would otherwise oversubscribe them). ``address``: a running Ray cluster's (``ray start
--head`` on one machine, ``ray start --address=...`` on the others), the same number of
actors spread over it; the workers there need this workspace installed at the same path.
``on_result(job, result)`` is called in this process as each result arrives (in completion
order), so a caller can save each at once and resume after a crash; one progress bar counts
them all.
"""
from __future__ import annotations

from typing import Callable, Iterable

from tqdm import tqdm

# One thread per library in a worker process (torch and OpenMP read these at import time).
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OMP_WAIT_POLICY": "PASSIVE", "MKL_NUM_THREADS": "1",
              "SCULPT_MPM_THREADS": "1"}


class _Worker:
    """A Ray actor around one worker made by ``factory``, in its own process."""

    def __init__(self, factory):
        self.run = factory()

    def __call__(self, index, job):
        return index, self.run(job)


def run_jobs(jobs: Iterable, factory: Callable[[], Callable], workers: int = 1,
             address: str | None = None, on_result: Callable | None = None,
             desc: str = "jobs", unit: str = "job") -> list:
    """Results in the jobs' order (``on_result`` sees each as it arrives)."""
    jobs = list(jobs)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    results = [None] * len(jobs)
    bar = tqdm(total=len(jobs), desc=desc, unit=unit)
    if workers == 1 and address is None:
        run = factory()
        for i, job in enumerate(jobs):
            results[i] = run(job)
            bar.update()
            if on_result is not None:
                on_result(job, results[i])
        bar.close()
        return results
    import ray
    from ray.util import ActorPool
    own = not ray.is_initialized()
    if own:
        ray.init(address=address, num_cpus=None if address else workers,
                 include_dashboard=False, log_to_driver=False,
                 runtime_env={"env_vars": dict(WORKER_ENV)})
    try:
        actor = ray.remote(num_cpus=1)(_Worker)
        pool = ActorPool([actor.remote(factory) for _ in range(workers)])
        for i, result in pool.map_unordered(lambda a, item: a.__call__.remote(*item),
                                            list(enumerate(jobs))):
            results[i] = result
            bar.update()
            if on_result is not None:
                on_result(jobs[i], result)
    finally:
        bar.close()
        if own:
            ray.shutdown()
    return results

