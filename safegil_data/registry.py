"""Registries of systems (and, later, injectors and scenes) by name, in the style of mujoco_playground."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from safegil_data.errors import SafegilError

_SYSTEMS: dict[str, Callable[..., Any]] = {}
_SYSTEM_MODULES = ("safegil_data.systems.dubins", "safegil_data.systems.unicycle", "safegil_data.systems.quadrotor",
                   "safegil_data.systems.racecar")


def register_system(name: str):
    def add(factory):
        if name in _SYSTEMS and _SYSTEMS[name] is not factory:
            raise KeyError(f"system {name!r} is already registered")
        _SYSTEMS[name] = factory
        return factory

    return add


def _load_builtin() -> None:
    for module in _SYSTEM_MODULES:
        importlib.import_module(module)


def system_names() -> list[str]:
    _load_builtin()
    return sorted(_SYSTEMS)


TRACK_SYSTEMS = ("racecar",)  # systems bound to a race track (they take ``track`` and ``laps``)


def make_track_aware_system(name: str, track=None, laps: int | None = None):
    """``make_system`` with the CLI's --track / --laps, which only track-bound systems accept."""
    overrides = {k: v for k, v in (("track", track), ("laps", laps)) if v is not None}
    if overrides and name not in TRACK_SYSTEMS:
        flags = " and ".join(f"--{k}" for k in overrides)
        raise SafegilError(f"{flags} {'is' if len(overrides) == 1 else 'are'} for the racecar; system {name!r} "
                           "uses --scene")
    return make_system(name, **overrides)


def make_system(name: str, **overrides: Any):
    """Build a registered system by name, with keyword overrides of its defaults."""
    _load_builtin()
    if name not in _SYSTEMS:
        raise SafegilError(f"unknown system {name!r}; choose one of: {', '.join(sorted(_SYSTEMS))}")
    return _SYSTEMS[name](**overrides)
