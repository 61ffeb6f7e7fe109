"""Fast batches for lerobot's training loop: a state-only dataset read once into tensors, a batch = one index.

lerobot 0.6.1 builds its ``DataLoader`` inside ``train()`` from the dataset that ``make_train_eval_datasets``
returns, with PyTorch's ``default_collate``; nothing else about the loop is configurable from outside. So the
cleanest route that keeps the loop (sampler, processors, optimizer and scheduler presets, gradient clipping,
checkpoints) exactly lerobot's is to hand it a prepared dataset:

- :class:`InMemoryFrames` wraps the ``LeRobotDataset`` (``meta``, ``episodes`` and every other attribute are the
  wrapped dataset's) and implements ``__getitems__``, which the ``DataLoader`` calls with a whole batch of indices.
  It answers with the batch already collated, as a one-element list holding a :class:`CollatedBatch`.
- :class:`CollatedBatch` is registered in ``default_collate_fn_map`` (PyTorch's documented way to extend
  ``default_collate``), so collating that list returns the batch as it is. No other type's collation changes.
- lerobot's ``EpisodeAwareSampler`` spends a Python call per frame on each index; its subclass here computes an
  epoch's order in one vectorized pass (the same order).
- :func:`lerobot_training_data` hands both to one ``train()`` call: it swaps lerobot's ``make_train_eval_datasets``
  and ``EpisodeAwareSampler`` in ``lerobot_train`` for that call only and restores them on every exit path.
- With the data this fast, accelerate's own per-step overhead shows: it searches ``sys.path`` for two optional
  packages (``lomo_optim``, ``deepspeed``) three times every step. The same block answers those checks from one
  lookup each, and restores accelerate's functions on exit. The step itself is unchanged.

The batch is the one lerobot's default path builds (every key, value and dtype; tested), so training from it gives
bit-identical weights. Datasets with images, videos, language columns, delta windows or image transforms take
lerobot's default path unchanged.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator

import numpy as np
import torch
from torch.utils.data import Dataset
from torch.utils.data._utils.collate import default_collate_fn_map

from safegil_data.patching import swapped


class CollatedBatch(dict):
    """A batch that is already collated: ``default_collate`` passes it through."""


class TaskStrings(list):
    """A batch's task strings (a plain list to every reader) that moving to a device leaves as they are.

    accelerate's ``send_to_device`` sends any object with a ``to`` method through it, and recurses into a plain
    list element by element, a Python call per string of every batch.
    """

    def to(self, *args, **kwargs) -> TaskStrings:
        return self


def _pass_through(batch: list[CollatedBatch], *, collate_fn_map=None) -> dict:
    (collated,) = batch
    return dict(collated)


default_collate_fn_map.setdefault(CollatedBatch, _pass_through)


def _episode_aware_sampler_class():
    from lerobot.datasets import EpisodeAwareSampler

    class VectorizedEpisodeAwareSampler(EpisodeAwareSampler):
        """lerobot's sampler with each epoch's order computed in one vectorized pass: the same indices, in the
        same order (tested), without a Python call per frame."""

        def _iter_epoch(self, epoch: int, start: int):
            if self.shuffle:
                positions = torch.randperm(self._num_frames, generator=self._epoch_generator(epoch)).numpy()[start:]
            else:
                positions = np.arange(start, self._num_frames)
            episode = np.searchsorted(self._cum_lengths, positions, side="right")  # (F,)
            before = np.concatenate([[0], self._cum_lengths])[episode]  # frames of the earlier episodes
            absolute = (self._starts[episode] + positions - before).tolist()
            if self._absolute_to_relative is not None:
                absolute = [self._absolute_to_relative[i] for i in absolute]
            yield from absolute

    return VectorizedEpisodeAwareSampler


def fast_path_supported(dataset) -> bool:
    """True for a dataset whose frames are rows of numbers (what safegil writes): no decoding, no windows."""
    meta = dataset.meta
    return (not meta.camera_keys and not meta.video_keys and not getattr(meta, "has_language_columns", False)
            and dataset.delta_timestamps is None and getattr(dataset, "image_transforms", None) is None)


class InMemoryFrames(Dataset):
    """Every frame of a state-only ``LeRobotDataset`` as tensors (F, ...) in memory; batches by indexing."""

    def __init__(self, dataset) -> None:
        if not fast_path_supported(dataset):
            raise ValueError("InMemoryFrames needs a dataset without images, videos, language or delta windows")
        self.wrapped = dataset
        # the default path's own conversion (lerobot's hf transform, row by row), once, then stacked: equal values
        # and dtypes by construction
        columns = dataset.hf_dataset[:]  # {column: [tensor per frame]}
        self.columns: dict[str, torch.Tensor] = {key: torch.stack(values) for key, values in columns.items()}
        # task_index -> task, as an array so that a batch looks its tasks up in one indexing
        self.task_names = np.array([str(name) for name in dataset.meta.tasks.index], dtype=object)

    def __len__(self) -> int:
        return len(self.wrapped)

    def __getattr__(self, name: str):  # meta, episodes, num_frames, ...: the wrapped dataset's
        if name in ("wrapped", "columns", "task_names"):
            raise AttributeError(name)
        return getattr(self.wrapped, name)

    def __getitem__(self, index: int) -> dict:
        return self.wrapped[index]

    def __getitems__(self, indices: list[int]) -> list[CollatedBatch]:
        rows = torch.from_numpy(np.asarray(indices, dtype=np.int64))  # (B,); numpy reads a list of ints faster
        batch = CollatedBatch({key: column.index_select(0, rows) for key, column in self.columns.items()})  # (B, ...)
        batch["task"] = TaskStrings(self.task_names[batch["task_index"].numpy()].tolist())
        return [batch]


def _per_step_package_checks():
    """(module, name) of the package checks that accelerate repeats on every optimizer step, each an ``importlib``
    search of ``sys.path`` (docs/benchmarks.md has what they cost): ``is_lomo_available`` twice in its optimizer's
    ``step``, ``is_deepspeed_available`` once in ``unwrap_model``. An accelerate without one of these names is
    left as it is."""
    import accelerate.optimizer
    import accelerate.utils.other

    places = ((accelerate.optimizer, "is_lomo_available"), (accelerate.utils.other, "is_deepspeed_available"))
    return tuple((module, name) for module, name in places if callable(getattr(module, name, None)))


@contextlib.contextmanager
def lerobot_training_data(fast: bool = True) -> Iterator[None]:
    """Within the block, lerobot's ``train()`` trains on :class:`InMemoryFrames` where the dataset allows it, and
    accelerate answers its per-step package checks from one lookup (no package is installed during a run)."""
    import lerobot.scripts.lerobot_train as lerobot_train

    if not fast:
        yield
        return
    original = lerobot_train.make_train_eval_datasets

    def prepared(cfg):
        train, held_out = original(cfg)
        if fast_path_supported(train):
            train = InMemoryFrames(train)
        return train, held_out

    with contextlib.ExitStack() as stack:
        stack.enter_context(swapped(lerobot_train, "make_train_eval_datasets", prepared))
        stack.enter_context(swapped(lerobot_train, "EpisodeAwareSampler", _episode_aware_sampler_class()))
        for module, name in _per_step_package_checks():
            stack.enter_context(swapped(module, name, functools.cache(getattr(module, name))))
        yield


@contextlib.contextmanager
def quiet_lerobot_training() -> Iterator[None]:
    """Within the block, lerobot's ``train()`` logs warnings only and shows no bar: for a caller that runs many
    short trainings and reports on them itself (``safegil bench train``). lerobot hides its bar inside SLURM; this
    hides it the same way."""
    import lerobot.scripts.lerobot_train as lerobot_train

    with swapped(lerobot_train, "init_logging", functools.partial(lerobot_train.init_logging,
                                                                  console_level="WARNING")), \
            swapped(lerobot_train, "inside_slurm", lambda: True):
        yield


@contextlib.contextmanager
def one_line_config_log() -> Iterator[None]:
    """Within the block, lerobot's ``train()`` logs its configuration as one line instead of its whole dict,
    pretty-printed, for every seed; the whole of it is still saved as train_config.json in every checkpoint."""
    import lerobot.scripts.lerobot_train as lerobot_train

    def summary(config: dict) -> str:
        return (f"lerobot train: policy {config['policy']['type']}, {config['steps']} steps of batch "
                f"{config['batch_size']}, seed {config['seed']}, dataset {config['dataset']['root']} (the whole "
                "configuration: train_config.json in each checkpoint)")

    with swapped(lerobot_train, "pformat", summary):
        yield
