"""Scoped patches of other libraries' module attributes and settings: in place for one block, undone on every exit
path.

safegil never patches lerobot, ``datasets`` or accelerate process-wide; where one of their passes does work that a
state-only dataset does not need, the call that skips it swaps the attribute for its own duration only.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator


@contextlib.contextmanager
def swapped(module, name: str, value) -> Iterator[None]:
    """``module.name`` is ``value`` within the block, and its original again after it, error or not."""
    original = getattr(module, name)
    setattr(module, name, value)
    try:
        yield
    finally:
        setattr(module, name, original)


@contextlib.contextmanager
def torch_threads(count: int) -> Iterator[None]:
    """torch's intra-op CPU threads are ``count`` within the block, and what they were again after it."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(count)
    try:
        yield
    finally:
        torch.set_num_threads(before)
