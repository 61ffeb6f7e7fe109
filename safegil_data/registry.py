"""Systems by name, in the style of mujoco_playground: each system module registers its class once.

Every module of ``safegil_data.systems`` is imported on first use, so a new system is one new module there (or
any module that calls ``register_system`` before the system is asked for); nothing else lists system names.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable
from typing import Any

from safegil_data.errors import SafegilError

_SYSTEMS: dict[str, Callable[..., Any]] = {}


def register_system(name: str):
    def add(factory):
        if name in _SYSTEMS and _SYSTEMS[name] is not factory:
            raise KeyError(f"system {name!r} is already registered")
        _SYSTEMS[name] = factory
        return factory

    return add


def _load_builtin() -> None:
    import safegil_data.systems as package

    for module in pkgutil.iter_modules(package.__path__):
        importlib.import_module(f"{package.__name__}.{module.name}")


def system_names(*, tasks_only: bool = False) -> list[str]:
    """Registered systems; ``tasks_only``: those with a task to demonstrate and evaluate."""
    _load_builtin()
    from safegil_data.systems.task import TaskSystem

    return sorted(n for n, f in _SYSTEMS.items() if not tasks_only or (isinstance(f, type)
                                                                       and issubclass(f, TaskSystem)))


def system_class(name: str):
    """The registered factory (a class for the built-in systems) of ``name``, without building it."""
    _load_builtin()
    if name not in _SYSTEMS:
        raise SafegilError(f"unknown system {name!r}; choose one of: {', '.join(sorted(_SYSTEMS))}")
    return _SYSTEMS[name]


def make_track_aware_system(name: str, track=None, laps: int | None = None):
    """``make_system`` with the CLI's --track / --laps, which only track-bound systems accept."""
    overrides = {k: v for k, v in (("track", track), ("laps", laps)) if v is not None}
    if overrides and not getattr(system_class(name), "track_bound", False):
        flags = " and ".join(f"--{k}" for k in overrides)
        bound = [n for n in system_names() if getattr(_SYSTEMS[n], "track_bound", False)]
        raise SafegilError(f"{flags} {'is' if len(overrides) == 1 else 'are'} for track-bound systems "
                           f"({', '.join(bound)}); system {name!r} uses --scene")
    return make_system(name, **overrides)


def make_system(name: str, **overrides: Any):
    """Build a registered system by name, with keyword overrides of its defaults."""
    return system_class(name)(**overrides)
