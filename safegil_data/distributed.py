"""Collection spread over a Ray cluster: waves of episodes are tasks, gathered in episode order by the driver.

Each wave carries its episodes' own seeds (the per-episode SeedSequence streams), so the dataset does not depend
on the number of workers or on which task finishes first: the driver hands episodes to the writer in index
order, exactly as one process does. A task whose worker dies is retried by Ray and gives the same episodes.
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


def _collect_wave(collection, lo: int, hi: int, torch_threads: int, simulator_threads: int) -> list:
    import torch

    from safegil_data.collection import collect
    from safegil_data.worlds.mujoco_rollout import set_simulator_threads

    # torch keeps the driver's thread count: a batch-1 matrix product (the last episode of a wave running alone)
    # rounds differently with another count, and the dataset must not depend on the number of workers. The
    # simulator's threads, which change no result, are the worker's share of the cores.
    torch.set_num_threads(torch_threads)
    set_simulator_threads(simulator_threads)
    return collect(collection, start=lo, stop=hi)


def collect_on_cluster(collection, cluster: ClusterConfig, *, start: int, on_episode: Callable,
                       on_step: Callable[[int], None], on_finish: Callable[[str], None]) -> None:
    """Episodes start..E-1 as one Ray task per wave of ``batch_size``; results reach ``on_episode`` in order."""
    with ray_cluster(cluster) as ray:
        import torch

        from safegil_data.collection import episode_waves

        slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
        share = max(1, (os.cpu_count() or 1) // slots)
        task = ray.remote(num_cpus=1, max_retries=TASK_RETRIES)(_collect_wave)
        refs = [task.remote(collection, lo, hi, torch.get_num_threads(), share)
                for lo, hi in episode_waves(collection, start)]
        for ref in refs:  # in episode order, whatever order they finish in
            for episode in ray.get(ref):
                on_step(episode.length)
                on_finish(episode.termination)
                on_episode(episode)
