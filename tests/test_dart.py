"""DART: the covariance estimate, the injected noise, the labels, and the rounds through the collect stage."""

import json

import numpy as np
import pandas as pd
import pytest
import torch
from typer.testing import CliRunner

from pipelines.cli import app
from safegil_data.collection import CollectionConfig, collect
from safegil_data.dart import DartConfig, NoiseActor, estimate_covariance, run_dart

TINY = {"max_steps": 12}


def test_the_covariance_is_the_mean_over_episodes_of_the_per_step_outer_products():
    expert = [np.array([[1.0, 0.0], [0.0, 2.0]]), np.array([[3.0, 3.0]])]
    learner = [np.zeros((2, 2)), np.array([[1.0, 2.0]])]
    # episode 1: errors (1, 0) and (0, 2) -> ([[1, 0], [0, 0]] + [[0, 0], [0, 4]]) / 2; episode 2: (2, 1) outer
    expected = (np.array([[0.5, 0.0], [0.0, 2.0]]) + np.array([[4.0, 2.0], [2.0, 1.0]])) / 2
    np.testing.assert_allclose(estimate_covariance(expert, learner), expected)
    scaled = estimate_covariance(expert, learner, alpha=0.3)  # DART: alpha / (T tr(Sigma)) Sigma, T = 1.5
    np.testing.assert_allclose(scaled, expected * 0.3 / (1.5 * np.trace(expected)))


def test_the_injected_noise_has_the_estimated_covariance():
    sigma = np.array([[0.04, 0.01], [0.01, 0.09]])
    actor = NoiseActor(sigma)
    label = torch.full((20_000, 2), 0.5)
    generators = [torch.Generator().manual_seed(i) for i in range(len(label))]
    noise = (actor(None, None, label, generators) - label).numpy().astype(np.float64)  # (20000, 2)
    # sampling error of a covariance entry with 20,000 draws is below 1e-3 here; 3e-3 is a generous margin
    np.testing.assert_allclose(np.cov(noise.T), sigma, atol=3e-3)
    assert abs(noise.mean()) < 5e-3


def test_rounds_label_the_noise_free_expert_action_with_the_estimated_noise():
    config = CollectionConfig("unicycle", "dart", 2, seed=3, **TINY)
    zero_learner = lambda x, obs, scenes, task: torch.zeros(len(obs), 2)  # noqa: E731
    estimates = []
    episodes = run_dart(config, DartConfig(rounds=2), lambda aggregate, r: zero_learner,
                        on_round=lambda r, agg: estimates.append(len(agg)))
    assert [e.extra["round"] for e in episodes] == [0, 0, 1, 1] and estimates == [2, 4]
    bc = collect(CollectionConfig("unicycle", "none", 2, seed=3, **TINY))
    for ours, theirs in zip(episodes[:2], bc, strict=True):  # round 0 is BC's data of the same seed
        np.testing.assert_array_equal(ours.action, theirs.action)
        assert np.all(np.array(ours.extra["noise_covariance"]) == 0)
    # a zero learner's error is the expert's action: Sigma_hat = mean over round-0 episodes of (1/T) sum a a^T
    expected = np.mean([e.action.T.astype(np.float64) @ e.action / e.length for e in episodes[:2]], axis=0)
    for e in episodes[2:]:
        np.testing.assert_allclose(e.extra["noise_covariance"], expected, rtol=1e-6)
        np.testing.assert_allclose(e.applied_action - e.action, e.disturbance, atol=1e-6)  # label: noise-free
        assert np.abs(e.disturbance).max() > 0.05


def test_collect_dart_writes_rounds_and_covariances(tmp_path):
    result = CliRunner().invoke(app, ["collect", "--system", "unicycle", "--method", "dart", "--episodes", "2",
                                      "--rounds", "2", "--learner-steps", "5", "--max-steps", "12", "--out",
                                      str(tmp_path / "dart"), "--no-record"])
    assert result.exit_code == 0, result.output
    (meta,) = (tmp_path / "dart" / "meta" / "episodes").rglob("*.parquet")
    frame = pd.read_parquet(meta)
    assert frame["safegil/round"].tolist() == [0, 0, 1, 1]
    covariances = [np.array(json.loads(c)) for c in frame["safegil/noise_covariance"]]
    assert all(c.shape == (2, 2) for c in covariances) and np.all(covariances[0] == 0) and covariances[2][0, 0] > 0
    config = json.loads((tmp_path / "dart" / "safegil" / "config.json").read_text())
    assert config["dart"]["rounds"] == 2 and "DART" in (tmp_path / "dart" / "README.md").read_text()
    summary = json.loads((tmp_path / "dart" / "safegil" / "summary.json").read_text())
    assert [r["episodes"] for r in summary["rounds"]] == [2, 4]


def test_bad_dart_settings():
    with pytest.raises(ValueError, match="dart alpha=0"):
        DartConfig(alpha=0)
    with pytest.raises(ValueError, match="dart rounds=0"):
        DartConfig(rounds=0)
