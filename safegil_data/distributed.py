"""Work spread over a Ray cluster: collection's waves of episodes, evaluation's (checkpoint, scene) cases and
training's seeds are tasks, gathered in their own order by the driver.

Each task carries its own seeds (a wave its episodes' SeedSequence streams, a case its starts and controller
seed, a training run its seed), so the result does not depend on the number of workers or on which task
finishes first: the driver hands results on in order, exactly as one process does. A task whose worker dies is
retried by Ray and gives the same result. Workers keep the driver's torch thread count (a matrix product rounds
differently with another count) and get their share of the cores for the simulator.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from safegil_data.errors import SafegilError

TASK_RETRIES = 3  # a wave whose worker dies (killed process, lost node) is run again, up to this many times


@dataclass(frozen=True)
class ClusterConfig:
    workers: int = 0  # Ray workers of a local cluster started for the command; 0 = no Ray (one process)
    address: str | None = None  # an existing cluster instead ("auto" or host:port); workers then caps the tasks

    def __post_init__(self) -> None:
        if self.workers < 0:
            raise SafegilError(f"workers={self.workers} must be >= 0 (0 = one process, no Ray)")
        if self.address is not None and not self.address.strip():
            raise SafegilError("ray address is empty; pass auto or host:port")

    @property
    def enabled(self) -> bool:
        return self.workers > 0 or self.address is not None

    def to_dict(self) -> dict:
        return {"workers": self.workers, "address": self.address}


@contextlib.contextmanager
def ray_cluster(config: ClusterConfig) -> Iterator[object]:
    """``ray`` connected to the configured cluster for the block: started (and stopped) here when local."""
    import ray

    if config.address is not None:
        ray.init(address=config.address, log_to_driver=False, configure_logging=False)
    else:
        ray.init(num_cpus=config.workers, include_dashboard=False, log_to_driver=False, configure_logging=False,
                 object_store_memory=256 * 2**20)
    try:
        yield ray
    finally:
        ray.shutdown()


def _collect_wave(collection, lo: int, hi: int) -> list:
    from safegil_data.collection import collect

    return collect(collection, start=lo, stop=hi)


def _run_task(fn: Callable, args: tuple, torch_threads: int, simulator_threads: int):
    import torch

    from safegil_data.worlds.mujoco_rollout import set_simulator_threads

    torch.set_num_threads(torch_threads)
    set_simulator_threads(simulator_threads)
    return fn(*args)


def alive_worker_slots(ray) -> int:
    """CPU slots of the cluster's live nodes: what a lost node takes away (a killed worker process is replaced)."""
    return int(sum(node["Resources"].get("CPU", 0) for node in ray.nodes() if node.get("Alive")))


def map_on_cluster(cluster: ClusterConfig, fn: Callable, jobs: list[tuple],
                   on_result: Callable[[int, object], None] | None = None,
                   on_workers: Callable[[int], None] | None = None) -> list:
    """``[fn(*job) for job in jobs]`` as one Ray task per job, in job order. With ``on_result(i, result)`` each
    result goes there as it is taken, in order, and is not kept (a collection's episodes go to the writer). ``fn``
    must be importable by the workers (a module-level function). ``on_workers(slots)`` hears the live worker
    slots about once a second while results are awaited."""
    with ray_cluster(cluster) as ray:
        import torch

        slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
        share = max(1, (os.cpu_count() or 1) // slots)
        task = ray.remote(num_cpus=1, max_retries=TASK_RETRIES)(_run_task)
        refs = [task.remote(fn, job, torch.get_num_threads(), share) for job in jobs]
        results = []
        for i in range(len(refs)):
            while on_workers is not None:
                on_workers(alive_worker_slots(ray))
                if ray.wait([refs[i]], timeout=1.0)[0]:
                    break
            result = ray.get(refs[i])
            refs[i] = None  # frees the object store's copy
            if on_result is None:
                results.append(result)
            else:
                on_result(i, result)
        return results


def collect_on_cluster(collection, cluster: ClusterConfig, *, start: int, on_episode: Callable,
                       on_step: Callable[[int], None], on_finish: Callable[[str], None],
                       on_workers: Callable[[int], None] | None = None) -> None:
    """Episodes start..E-1 as one Ray task per wave of ``batch_size``; results reach ``on_episode`` in order."""
    from safegil_data.collection import episode_waves

    def take(_, episodes: list) -> None:
        for episode in episodes:
            on_step(episode.length)
            on_finish(episode.termination)
            on_episode(episode)

    map_on_cluster(cluster, _collect_wave, [(collection, lo, hi) for lo, hi in episode_waves(collection, start)],
                   on_result=take, on_workers=on_workers)
