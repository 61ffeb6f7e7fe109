"""matplotlib's pyplot on the Agg backend (no display needed), imported on first use; nothing else loads here."""

from __future__ import annotations


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
