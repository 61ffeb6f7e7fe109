"""Evaluation suites: unseen scenes drawn from a system's training distribution, on streams no collection uses.

Every random stream of a collection is ``SeedSequence(e, spawn_key=(k,))``: episode seeds ``e`` are spawned from
the collection seed, and each episode spawns its scene, expert and injector streams from its own seed, so their
spawn keys have length 1 (DAgger's rounds go through the same spawning). A suite's scene ``j`` is drawn from
``SeedSequence(scene_seed, spawn_key=(SUITE_SPAWN_KEY, j))``: a spawn key of length 2, an input no collection ever
gives SeedSequence, so suite and training scenes could only meet through a collision of SeedSequence's 128-bit
hash, whatever the two seeds are.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from safegil_data.scenes import Scene

SUITE_SPAWN_KEY = 0x5CE7E5  # "scenes": the first spawn-key word of every evaluation-suite stream


def suite_generator(scene_seed: int, index: int) -> np.random.Generator:
    """The stream of suite scene ``index`` (its scene, then its starts)."""
    if scene_seed < 0:
        raise ValueError(f"scene_seed={scene_seed} must be >= 0")
    return np.random.default_rng(np.random.SeedSequence(scene_seed, spawn_key=(SUITE_SPAWN_KEY, index)))


def suite_cases(system, count: int, scene_seed: int, starts: int) -> list[tuple[Scene, np.ndarray]]:
    """``count`` unseen scenes of ``system``'s training distribution, each with ``starts`` start states."""
    cases = []
    for j in range(count):
        rng = suite_generator(scene_seed, j)
        scene = system.sample_scene(rng)
        scene = dataclasses.replace(scene, name=f"suite_{scene_seed}_{j:03d}")
        cases.append((scene, system.suite_starts(scene, starts, rng)))
    return cases
