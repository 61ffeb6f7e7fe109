"""`safegil edit`: subsets and merges that keep safegil's per-episode metadata, config, card and recording."""

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from pipelines.cli import app
from safegil_data.dataset import differing_files, read_episode_metadata, read_frames
from safegil_data.provenance import data_provenance

runner = CliRunner()
# A few 8-step unicycle episodes: seconds to collect
TINY = ["--system", "unicycle", "--samples", "16", "--horizon", "4", "--top-k", "2", "--max-steps", "8"]
MADE_BY_EDIT = {"README.md", "safegil/config.json", "safegil/recording.rrd", "safegil/summary.json"}


def _invoke(*args):
    result = runner.invoke(app, [str(a) for a in args])
    assert result.exit_code == 0, result.output
    return result


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    base = tmp_path_factory.mktemp("edit")
    _invoke("collect", *TINY, "--method", "mpc-safegil", "--episodes", 4, "--seed", 0, "--out", base / "guided")
    _invoke("collect", *TINY, "--method", "mpc-safegil", "--episodes", 2, "--seed", 0, "--out", base / "guided2")
    _invoke("collect", *TINY, "--method", "gaussian", "--episodes", 3, "--seed", 5, "--out", base / "noise")
    return base


def _frames_of(root, episode):
    frames = read_frames(root)
    return frames[frames["episode_index"] == episode].drop(columns=["episode_index", "index"]).reset_index(drop=True)


def test_a_prefix_subset_is_the_dataset_collecting_that_many_episodes_writes(made, tmp_path):
    _invoke("edit", "subset", made / "guided", "--episodes", "0:2", "--out", tmp_path / "sub")
    # Episode i's seed is spawned from the collection seed independently of the count: the same two episodes
    assert set(differing_files(tmp_path / "sub", made / "guided2")) <= MADE_BY_EDIT
    assert (tmp_path / "sub" / "meta" / "stats.json").read_bytes() == (made / "guided2" / "meta" / "stats.json"
                                                                       ).read_bytes()
    edited = json.loads((tmp_path / "sub" / "safegil" / "config.json").read_text())
    collected = json.loads((made / "guided2" / "safegil" / "config.json").read_text())
    assert edited.pop("edit")["sources"][0]["episodes"] == [0, 1]
    assert edited == collected  # what the stages read (method, episodes, system, scene, ...) is the collection's
    assert (tmp_path / "sub" / "safegil" / "recording.rrd").stat().st_size > 0


def test_a_subset_keeps_the_chosen_episodes_in_the_order_given(made, tmp_path):
    _invoke("edit", "subset", made / "guided", "--episodes", "3,0:2", "--out", tmp_path / "sub", "--no-record")
    source, edited = read_episode_metadata(made / "guided"), read_episode_metadata(tmp_path / "sub")
    assert edited["episode_index"].tolist() == [0, 1, 2]
    for new, old in enumerate([3, 0, 1]):
        for column in ("seed", "termination", "scene", "min_safety_margin_m", "final_state"):
            assert edited[column][new] == source[column][old], column
        pd.testing.assert_frame_equal(_frames_of(tmp_path / "sub", new), _frames_of(made / "guided", old))
    assert not (tmp_path / "sub" / "safegil" / "recording.rrd").exists()
    assert data_provenance(tmp_path / "sub")["demonstrations"] == 3


def test_a_merge_keeps_every_episode_and_where_it_came_from(made, tmp_path):
    _invoke("edit", "merge", made / "guided", made / "noise", "--out", tmp_path / "merged")
    merged = read_episode_metadata(tmp_path / "merged")
    assert merged["method"].tolist() == ["mpc-safegil"] * 4 + ["gaussian"] * 3
    assert merged["source_repo_id"].tolist() == ["local/unicycle_mpc_safegil"] * 4 + ["local/unicycle_gaussian"] * 3
    assert merged["source_episode"].tolist() == [0, 1, 2, 3, 0, 1, 2]
    noise = read_episode_metadata(made / "noise")
    assert merged["seed"].tolist()[4:] == noise["seed"].tolist()
    frames, parts = read_frames(tmp_path / "merged"), [read_frames(made / "guided"), read_frames(made / "noise")]
    assert len(frames) == sum(len(p) for p in parts)
    np.testing.assert_array_equal(np.stack(frames["action"]), np.concatenate([np.stack(p["action"]) for p in parts]))
    stats = json.loads((tmp_path / "merged" / "meta" / "stats.json").read_text())  # strict JSON, over all frames
    assert stats["action"]["count"] == [len(frames)]
    card = (tmp_path / "merged" / "README.md").read_text()
    assert "- gaussian" in card and "- mpc-safegil" in card and "collected with mpc-safegil, gaussian" in card
    provenance = data_provenance(tmp_path / "merged")
    assert provenance["method"] == "mpc-safegil+gaussian" and provenance["demonstrations"] == 7
    # inspect and train read it as any collected dataset
    _invoke("inspect", tmp_path / "merged", "--out", tmp_path / "inspect")
    shown = json.loads((tmp_path / "inspect" / "inspect.json").read_text())["datasets"][0]
    assert shown["episodes"] == 7 and shown["method"] == "mpc-safegil+gaussian"


def test_a_subset_of_a_merge_keeps_each_episodes_origin(made, tmp_path):
    _invoke("edit", "merge", made / "guided", made / "noise", "--out", tmp_path / "merged", "--no-record")
    _invoke("edit", "subset", tmp_path / "merged", "--episodes", "5,1", "--out", tmp_path / "sub", "--no-record")
    sub = read_episode_metadata(tmp_path / "sub")
    assert sub["method"].tolist() == ["gaussian", "mpc-safegil"] and sub["source_episode"].tolist() == [1, 1]
    assert json.loads((tmp_path / "sub" / "safegil" / "config.json").read_text())["config"]["method"] == \
        "gaussian+mpc-safegil"


def test_a_column_only_some_sources_have_is_filled_for_the_others(made, tmp_path):
    dart_like = tmp_path / "dart_like"  # DART's episodes carry their noise covariance; the others do not
    shutil.copytree(made / "noise", dart_like)
    for path in (dart_like / "meta" / "episodes").rglob("*.parquet"):
        table = pd.read_parquet(path)
        table["safegil/noise_covariance"] = json.dumps([[0.01, 0.0], [0.0, 0.02]])
        table.to_parquet(path)
    _invoke("edit", "merge", made / "guided", dart_like, "--out", tmp_path / "merged", "--no-record")
    merged = read_episode_metadata(tmp_path / "merged")
    assert merged["noise_covariance"].map(json.loads).tolist() == [None] * 4 + [[[0.01, 0.0], [0.0, 0.02]]] * 3


def test_a_merge_of_a_subset_names_where_each_episode_was_collected(made, tmp_path):
    _invoke("edit", "subset", made / "guided", "--episodes", "2,3", "--out", tmp_path / "sub", "--no-record")
    _invoke("edit", "merge", tmp_path / "sub", made / "noise", "--out", tmp_path / "merged", "--no-record")
    merged = read_episode_metadata(tmp_path / "merged")
    assert merged["source_repo_id"].tolist()[:2] == ["local/unicycle_mpc_safegil"] * 2
    assert merged["source_episode"].tolist() == [2, 3, 0, 1, 2]  # the collection's indices, not the subset's
    # a subset of that merge describes the methods it holds, not a count of merged datasets
    _invoke("edit", "subset", tmp_path / "merged", "--episodes", "4,0", "--out", tmp_path / "again", "--no-record")
    card = (tmp_path / "again" / "README.md").read_text()
    assert "collected with gaussian, mpc-safegil" in card and "merged from" not in card


def test_an_on_policy_dataset_from_another_device_is_edited_and_counted_by_episode(made, tmp_path):
    rounds = tmp_path / "rounds"  # what a DAgger collection records: episodes per round, and the rounds
    shutil.copytree(made / "guided", rounds)
    path = rounds / "safegil" / "config.json"
    recorded = json.loads(path.read_text())
    recorded["config"].update(method="dagger", device="cuda")
    recorded["dagger"] = {"rounds": 3, "beta": 0.5, "train_steps": 10, "hidden_dims": [8], "train_seed": 0}
    path.write_text(json.dumps(recorded))
    assert data_provenance(rounds)["demonstrations"] == 12  # 4 episodes per round x 3 rounds
    _invoke("edit", "subset", rounds, "--episodes", "0:2", "--out", tmp_path / "sub", "--no-record")
    assert data_provenance(tmp_path / "sub")["demonstrations"] == 2


def test_a_selection_must_name_each_episode_once():
    from pipelines.edit import Source
    from safegil_data.errors import SafegilError

    with pytest.raises(SafegilError, match="no episodes selected"):
        Source(Path("d"), ())
    with pytest.raises(SafegilError, match="episode 1 of 'd' is selected more than once"):
        Source(Path("d"), (1, 2, 1))
