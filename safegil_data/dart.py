"""DART (Laskey et al., CoRL 2017), a noise-injection baseline whose noise is estimated from the learner's errors.

Round 0 is the expert's own demonstrations (the BC data of the same seed). After each round the learner is trained
on the aggregate so far, and the noise covariance is estimated on the states of the latest round's episodes:

    Sigma_hat = mean over those episodes of (1/T) sum_t (pi*(x_t) - pi_theta(x_t)) (pi*(x_t) - pi_theta(x_t))^T

(optionally rescaled to a target expected error alpha, DART's Sigma_alpha = alpha / (T tr(Sigma_hat)) Sigma_hat,
with T the mean episode length). The next round executes actions drawn from N(pi*(x), Sigma_hat), clipped to the
control bounds, and records the noise-free expert action as the label. The aggregate of all rounds is the
dataset; every episode carries its round and the covariance it was collected with.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from safegil_data.collection import CollectionConfig, Episode, collect
from safegil_data.dagger import round_seed
from safegil_data.errors import SafegilError
from safegil_data.methods import MethodInfo, register_method


@dataclass(frozen=True)
class DartConfig:
    rounds: int = 4  # including round 0, the expert's demonstrations
    alpha: float | None = None  # target expected error (DART's alpha); None = the covariance as estimated
    train_steps: int = 1000  # lerobot steps for each intermediate learner
    train_seed: int = 0
    hidden_dims: tuple[int, ...] = (64, 64, 64)  # the intermediate learners' MLP (use the final policy's)

    def __post_init__(self) -> None:
        if self.rounds < 1:
            raise SafegilError(f"dart rounds={self.rounds} must be >= 1")
        if self.alpha is not None and not self.alpha > 0:
            raise SafegilError(f"dart alpha={self.alpha} must be > 0 (or unset)")
        if self.train_steps < 1:
            raise SafegilError(f"dart train_steps={self.train_steps} must be >= 1")


def estimate_covariance(expert: Sequence[np.ndarray], learner: Sequence[np.ndarray],
                        alpha: float | None = None) -> np.ndarray:
    """Sigma_hat (nu, nu) from per-episode expert and learner actions, each (T_i, nu), the formula above."""
    if not expert or len(expert) != len(learner):
        raise ValueError("estimate_covariance needs one learner action array per expert episode, at least one")
    per_episode = []
    for a, b in zip(expert, learner, strict=True):
        error = np.asarray(a, np.float64) - np.asarray(b, np.float64)  # (T, nu)
        per_episode.append(error.T @ error / len(error))  # (nu, nu)
    sigma = np.mean(per_episode, axis=0)
    if alpha is not None:
        mean_length = float(np.mean([len(a) for a in expert]))
        sigma = sigma * alpha / (mean_length * max(float(np.trace(sigma)), 1e-12))
    return sigma


class NoiseActor:
    """Executes pi*(x) + L z with z ~ N(0, I) from each episode's generator and L L^T = Sigma (the collection
    clips it to the control bounds); the label stays the noise-free expert action."""

    def __init__(self, covariance: np.ndarray, device: torch.device | str = "cpu") -> None:
        sigma = torch.as_tensor(covariance, dtype=torch.float64)
        jitter = 1e-12 * torch.eye(len(sigma), dtype=torch.float64)  # a singular estimate still factors
        self.factor = torch.linalg.cholesky(sigma + jitter).to(torch.float32).to(device)  # (nu, nu)

    def __call__(self, x, obs, label, generators):
        z = torch.stack([torch.randn(label.shape[1], generator=g) for g in generators]).to(label.device)  # (A, nu)
        return label + z @ self.factor.T  # (A, nu)


def learner_actions(learner, episodes: list[Episode]) -> list[np.ndarray]:
    """The learner's action at every recorded observation (its controller reads only the observation)."""
    out = []
    for e in episodes:
        obs = torch.from_numpy(e.observation)
        out.append(learner(torch.from_numpy(e.state), obs, None, None).cpu().numpy())
    return out


def run_dart(config: CollectionConfig, dart: DartConfig, train: Callable[[list[Episode], int], object],
             on_round: Callable[[int, list[Episode]], None] | None = None, **callbacks) -> list[Episode]:
    """``config.episodes`` episodes per round; ``train(aggregate, round)`` returns the learner for that round (a
    controller ``(x, obs, scenes, task) -> u``). Returns the aggregate, episodes numbered in round order, each with
    ``extra["round"]`` and ``extra["noise_covariance"]``."""
    aggregate: list[Episode] = []
    latest: list[Episode] = []
    nu = None
    for r in range(dart.rounds):
        covariance = None
        actor = None
        if r > 0:
            learner = train(aggregate, r)
            covariance = estimate_covariance([e.action for e in latest], learner_actions(learner, latest),
                                             dart.alpha)
            actor = NoiseActor(covariance, config.device)
        round_config = dataclasses.replace(config, seed=round_seed(config.seed, r), method="none")
        latest = collect(round_config, actor=actor, first_index=len(aggregate), **callbacks)
        nu = nu or latest[0].action.shape[1]
        for episode in latest:
            episode.extra["round"] = r
            episode.extra["noise_covariance"] = (np.zeros((nu, nu)) if covariance is None else covariance).tolist()
        aggregate.extend(latest)
        if on_round is not None:
            on_round(r, aggregate)
    return aggregate


register_method(MethodInfo("dart", "DART", "DART: rounds of expert demonstrations under Gaussian action noise whose "
                           "covariance is estimated from the learner's errors, aggregated", order=6, on_policy=True,
                           run_rounds=run_dart, settings="dart",
                           how="round r >= 1 executes clip(action + noise), noise ~ N(0, Sigma_hat) estimated from "
                               "the previous learner's errors (per episode in meta/episodes); `disturbance` is "
                               "the executed noise"))
