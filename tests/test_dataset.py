import json

import numpy as np
import pytest

from safegil_data.collection import CollectionConfig, collect
from safegil_data.dataset import (
    FRAME_FEATURES,
    DatasetWriter,
    differing_files,
    features_for,
    quiet_lerobot,
    read_episode_metadata,
    read_frames,
    write_episodes,
)
from safegil_data.mppi import MPPIConfig
from safegil_data.registry import make_system

quiet_lerobot()


@pytest.fixture(scope="module")
def episodes():
    return collect(CollectionConfig("unicycle", "mpc-safegil", 3, seed=0,
                                    adversary=MPPIConfig(num_samples=64, horizon=10, top_k=8)))


@pytest.fixture(scope="module")
def written(tmp_path_factory, episodes):
    root = tmp_path_factory.mktemp("ds") / "guided"
    system = make_system("unicycle")
    write_episodes(root, "local/test", system, "drive", episodes)
    return root


def test_lerobot_reads_back_every_value(written, episodes):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/test", root=written)
    assert ds.meta.info.codebase_version == "v3.0" and ds.fps == 10
    assert len(ds) == sum(e.length for e in episodes) and ds.num_episodes == 3
    offset = episodes[0].length + 4  # a frame of episode 1
    item = ds[offset]
    e = episodes[1]
    np.testing.assert_array_equal(item["observation.state"].numpy(), e.observation[4])
    np.testing.assert_array_equal(item["observation.environment_state"].numpy(), e.state[4])
    np.testing.assert_array_equal(item["action"].numpy(), e.action[4])
    np.testing.assert_array_equal(item["disturbance"].numpy(), e.disturbance[4])
    np.testing.assert_array_equal(item["applied_action"].numpy(), e.applied_action[4])
    np.testing.assert_array_equal(item["disturbance_bound"].numpy(), e.disturbance_bound[4])
    assert item["safety_margin"].item() == pytest.approx(float(e.safety_margin[4]))
    assert int(item["episode_index"]) == 1 and int(item["frame_index"]) == 4


def test_every_dimension_has_a_name(written):
    info = json.loads((written / "meta" / "info.json").read_text())
    for key in FRAME_FEATURES:
        feature = info["features"][key]
        assert len(feature["names"]) == feature["shape"][0]


def test_plain_pandas_and_datasets_read_it(written, episodes):
    import datasets

    frames = read_frames(written)
    assert len(frames) == sum(e.length for e in episodes)
    np.testing.assert_array_equal(np.stack(frames["action"].to_numpy()[: episodes[0].length]), episodes[0].action)
    hf = datasets.load_dataset("parquet", data_files=str(written / "data" / "*" / "*.parquet"), split="train")
    assert hf.num_rows == len(frames) and "disturbance" in hf.column_names


def test_episode_metadata_in_one_call(written, episodes):
    meta = read_episode_metadata(written)
    assert list(meta["episode_index"]) == [0, 1, 2]
    assert list(meta["termination"]) == [e.termination for e in episodes]
    assert list(meta["seed"]) == [e.seed for e in episodes]
    assert meta["obstacles"][2] == [[o.x, o.y, o.radius] for o in episodes[2].scene.obstacles]
    assert meta["min_safety_margin_m"][1] == pytest.approx(float(episodes[1].safety_margin.min()))


def test_fast_path_writes_the_same_files_as_lerobots_default(tmp_path, episodes):
    system = make_system("unicycle")
    fast = write_episodes(tmp_path / "fast", "local/test", system, "drive", episodes, fast=True)
    slow = write_episodes(tmp_path / "slow", "local/test", system, "drive", episodes, fast=False)
    assert len(list(fast.rglob("*.parquet"))) >= 3  # data, episodes and tasks tables are compared
    assert differing_files(fast, slow) == []


def test_features_describe_the_system():
    system = make_system("quadrotor")
    features = features_for(system)
    assert features["observation.state"]["shape"] == (10,) and features["action"]["names"] == ["roll_rad",
                                                                                                 "pitch_rad"]


def test_an_interrupt_mid_write_is_what_propagates_and_the_writer_lets_go(tmp_path, episodes):
    """A SIGTERM during ``save_episode`` can leave meta/stats.json cut short; releasing the writer then must not
    read it and raise a JSONDecodeError in place of the interrupt (the CLI would exit 1, not 143)."""
    import datasets.arrow_dataset as arrow_dataset
    import lerobot.datasets.dataset_writer as lerobot_writer

    patched = lerobot_writer.embed_images, arrow_dataset.generate_fingerprint
    root = tmp_path / "cut"
    with pytest.raises(KeyboardInterrupt), DatasetWriter(root, "local/test", make_system("unicycle"), "drive") as w:
        w.add(episodes[0])
        assert lerobot_writer.embed_images is not patched[0]  # the fast path is on while writing
        (root / "meta" / "stats.json").write_text('{"action": {"min": [0.0,')
        raise KeyboardInterrupt
    assert (lerobot_writer.embed_images, arrow_dataset.generate_fingerprint) == patched
    assert (root / "meta" / "stats.json").read_text() == '{"action": {"min": [0.0,'  # left as it was, not finished
