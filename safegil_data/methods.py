"""Methods by name: what each is called in reports and cards, and how it collects (an injector, or rounds).

Injectors (``safegil_data.injectors``), on-policy methods (``safegil_data.dagger``, ``safegil_data.dart``) and
training methods (``safegil_data.gail``) register here when their modules load; nothing else lists method names.
``expert`` is the reference row of every evaluation.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field

_BUILTIN_MODULES = ("safegil_data.injectors", "safegil_data.dagger", "safegil_data.dart", "safegil_data.gail.config")


@dataclass(frozen=True)
class MethodInfo:
    name: str
    label: str  # in reports and plots
    description: str  # in the dataset card
    order: int  # in reports: the reference and BC first
    on_policy: bool = False  # rounds of learner rollouts (run through its own module, not an injector)
    collects: bool = True  # a way of collecting data (the expert's own evaluation row does not)
    # on-policy methods: run_rounds(collection, settings, train, on_round, **callbacks) -> episodes, where
    # settings is the collect stage's config field named by ``settings`` (its rounds, learner training, ...)
    run_rounds: Callable | None = field(default=None, compare=False)
    settings: str | None = None
    how: str | None = None  # for the dataset card: what is executed, where it is not clip(action + disturbance)


_METHODS: dict[str, MethodInfo] = {}


def register_method(info: MethodInfo) -> MethodInfo:
    if info.name in _METHODS and _METHODS[info.name] != info:
        raise KeyError(f"method {info.name!r} is already registered")
    _METHODS[info.name] = info
    return info


register_method(MethodInfo("expert", "expert", "the privileged expert", 0, collects=False))


def _load_builtin() -> None:
    for module in _BUILTIN_MODULES:
        importlib.import_module(module)


def method_names() -> list[str]:
    """Every registered way of collecting data."""
    _load_builtin()
    return sorted(name for name, info in _METHODS.items() if info.collects)


def method_info(name: str) -> MethodInfo:
    """The registered method, or a plain description of an unknown name (a report of someone else's runs)."""
    if name in _METHODS:  # registered already (the expert always is): no need to import every method's code
        return _METHODS[name]
    _load_builtin()
    return _METHODS.get(name) or MethodInfo(name, name, name, len(_METHODS) + 1)
