"""The fast training data path: the same batches as lerobot's default path, hence the same weights."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file
from torch.utils.data import DataLoader

from pipelines import collect, train
from pipelines.collect import CollectConfig
from safegil_data.collection import CollectionConfig
from safegil_data.training import InMemoryFrames, fast_path_supported


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("fast") / "data"
    collect.run(CollectConfig(out_dir=root, collection=CollectionConfig(system="quadrotor", method="gaussian",
                                                                        episodes=3, seed=4), record=False))
    return root


def _lerobot_dataset(root):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset("local/quadrotor_gaussian", root=root)


def test_fast_batch_equals_lerobots_default_batch(dataset):
    ds = _lerobot_dataset(dataset)
    fast = InMemoryFrames(ds)
    indices = torch.randperm(len(ds), generator=torch.Generator().manual_seed(0))[:37].tolist()
    expected = next(iter(DataLoader(ds, batch_size=37, sampler=indices)))  # lerobot's path: items, then collate
    got = next(iter(DataLoader(fast, batch_size=37, sampler=indices)))
    assert sorted(got) == sorted(expected)
    for key, value in expected.items():
        if isinstance(value, torch.Tensor):
            assert got[key].dtype == value.dtype and got[key].shape == value.shape, key
            assert torch.equal(got[key], value), key
        else:
            assert got[key] == value, key
    assert fast.meta is ds.meta and len(fast) == len(ds)


def test_datasets_with_delta_windows_take_the_default_path(dataset):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    windowed = LeRobotDataset("local/quadrotor_gaussian", root=dataset, delta_timestamps={"action": [0.0, 1 / 15]})
    assert fast_path_supported(_lerobot_dataset(dataset)) and not fast_path_supported(windowed)
    with pytest.raises(ValueError, match="delta windows"):
        InMemoryFrames(windowed)


def _weights(out):
    (ckpt,) = train.checkpoints(out)
    return load_file(ckpt / "model.safetensors")


def test_fast_path_trains_bit_identical_weights_to_the_default_path_and_to_itself(dataset, tmp_path):
    def run(name, fast, seed=3):
        return _weights(train.run(train.TrainConfig(dataset=dataset, out_dir=tmp_path / name, seeds=(seed,),
                                                    steps=25, batch_size=16, fast_data=fast)))

    fast_a, fast_b, default, other_seed = run("a", True), run("b", True), run("d", False), run("s", True, seed=4)
    for key in fast_a:
        assert torch.equal(fast_a[key], fast_b[key]), key  # same seed, same data, same device
        assert torch.equal(fast_a[key], default[key]), key  # the same batches as lerobot's own data path
    assert not all(torch.equal(fast_a[k], other_seed[k]) for k in fast_a)  # the seed matters
    assert np.isfinite(torch.cat([v.flatten() for v in fast_a.values()]).numpy()).all()


def test_a_checkpoint_keeps_its_provenance_whatever_the_working_directory(dataset, tmp_path, monkeypatch):
    from safegil_data.provenance import checkpoint_provenance

    monkeypatch.chdir(dataset.parent)
    out = train.run(train.TrainConfig(dataset=Path(dataset.name), out_dir=tmp_path / "t", seeds=(5,), steps=2,
                                      batch_size=8))
    monkeypatch.chdir(tmp_path)  # evaluated from elsewhere
    (ckpt,) = train.checkpoints(out)
    found = checkpoint_provenance(ckpt)
    assert found["method"] == "gaussian" and found["demonstrations"] == 3 and found["system"] == "quadrotor"
    assert found["train_seed"] == 5 and Path(found["dataset"]) == dataset.resolve()


def test_the_fast_paths_swaps_last_one_block_and_are_undone_on_an_error():
    import accelerate.optimizer
    import accelerate.utils.other
    import lerobot.scripts.lerobot_train as lerobot_train

    from safegil_data.training import TaskStrings, lerobot_training_data

    places = ((lerobot_train, "make_train_eval_datasets"), (lerobot_train, "EpisodeAwareSampler"),
              (accelerate.optimizer, "is_lomo_available"), (accelerate.utils.other, "is_deepspeed_available"))
    before = [getattr(module, name) for module, name in places]
    with pytest.raises(RuntimeError, match="inside"), lerobot_training_data():
        inside = [getattr(module, name) for module, name in places]
        assert all(a is not b for a, b in zip(inside, before, strict=True))
        answers = [accelerate.optimizer.is_lomo_available() for _ in range(3)]
        assert answers == [before[2]()] * 3  # the same answer as accelerate's own check ...
        assert accelerate.optimizer.is_lomo_available.cache_info().misses == 1  # ... looked up once
        raise RuntimeError("inside")
    assert all(getattr(module, name) is original for (module, name), original in zip(places, before, strict=True))
    tasks = TaskStrings(["fly", "fly"])
    assert tasks.to("cpu") is tasks and tasks == ["fly", "fly"]  # accelerate moves it as it is: no per-string walk


def test_a_seed_trains_on_the_configured_threads_and_the_process_keeps_its_own(dataset, tmp_path, monkeypatch):
    seen = []

    def counting(config, seed, output_dir):
        seen.append((config.method, torch.get_num_threads()))
        if config.method == "bc":
            train.train_one(config, seed, output_dir)

    assert train.TrainConfig(dataset=dataset, out_dir=tmp_path / "x").threads == 1  # the registered default
    monkeypatch.setitem(train.TRAINERS, "bc", train.Trainer(counting, threads=1))
    monkeypatch.setitem(train.TRAINERS, "gail", train.Trainer(counting, gail_settings=True, cpu_only=True))
    before = torch.get_num_threads()
    torch.set_num_threads(3)
    try:
        for name, method, threads in (("bc", "bc", None), ("bc2", "bc", 2), ("gail", "gail", None)):
            out = train.run(train.TrainConfig(dataset=dataset, out_dir=tmp_path / name, seeds=(0, 1), steps=2,
                                              batch_size=8, threads=threads, method=method))
            assert torch.get_num_threads() == 3
            recorded = json.loads((out / "train.json").read_text())["config"]["threads"]
            assert recorded == {"bc": 1, "bc2": 2, "gail": None}[name]  # the count each seed trained on
        # bc: one thread by default; gail: the process's (its simulator pool sizes itself from it)
        assert seen == [("bc", 1), ("bc", 1), ("bc", 2), ("bc", 2), ("gail", 3), ("gail", 3)]
        from safegil_data.patching import torch_threads

        with pytest.raises(RuntimeError), torch_threads(1):
            assert torch.get_num_threads() == 1
            raise RuntimeError
        assert torch.get_num_threads() == 3
    finally:
        torch.set_num_threads(before)


def test_quiet_training_shows_no_log_or_bar_and_the_next_training_does(dataset, tmp_path, capfd):
    from safegil_data.training import quiet_lerobot_training

    def once(name):
        train.run(train.TrainConfig(dataset=dataset, out_dir=tmp_path / name, seeds=(0,), steps=2, batch_size=8))
        captured = capfd.readouterr()
        return captured.out + captured.err

    with quiet_lerobot_training():
        quiet = once("quiet")
    loud = once("loud")
    assert "INFO" not in quiet and "Training" not in quiet
    assert "INFO" in loud and "Training" in loud  # lerobot's own log and bar, as `safegil train` shows them
    assert "lerobot train: policy safegil_mlp, 2 steps of batch 8, seed 0" in loud  # its config in one line
    assert "'optimizer'" not in loud  # not the whole dict
