"""Where a checkpoint's data came from (method, demonstrations, system), stored with the checkpoint itself."""

from __future__ import annotations

import json
from pathlib import Path

from safegil_data.dataset_files import safegil_config

PROVENANCE = "safegil_provenance.json"  # beside model.safetensors in every checkpoint safegil trains


def data_provenance(dataset: Path) -> dict:
    """method, demonstrations (all rounds of an on-policy method), system and d_bar_max / u_bar of a dataset; None
    where unknown."""
    dataset = Path(dataset).resolve()
    out = {"dataset": str(dataset), "method": None, "demonstrations": None, "system": None, "d_bar_max_fraction": None}
    saved = safegil_config(dataset)
    if saved:
        collection = saved.get("config", {})
        from safegil_data.methods import method_info

        settings = method_info(collection.get("method") or "").settings  # on-policy: rounds of episodes
        rounds = saved.get(settings, {}).get("rounds", 1) if settings else 1
        episodes = collection.get("episodes")
        out.update(method=collection.get("method"), system=collection.get("system"),
                   demonstrations=None if episodes is None else episodes * rounds,
                   d_bar_max_fraction=saved.get("d_bar_max_fraction"))
    return out


def checkpoint_provenance(checkpoint: Path | None) -> dict:
    """Which data and seed a checkpoint came from: method, number of demonstrations, training seed."""
    if checkpoint is None:
        return {"checkpoint": "expert", "method": "expert", "demonstrations": None, "train_seed": None}
    checkpoint = Path(checkpoint)
    out = {"checkpoint": str(checkpoint), "method": None, "demonstrations": None, "train_seed": None}
    stored = checkpoint / PROVENANCE
    if stored.is_file():  # written by `safegil train`: holds even after the dataset moved
        try:
            return {**out, **json.loads(stored.read_text())}
        except (json.JSONDecodeError, TypeError):
            from safegil_data.errors import SafegilError

            raise SafegilError(f"{str(stored)!r} is not valid provenance JSON") from None
    train_config = checkpoint / "train_config.json"
    if train_config.is_file():  # a plain lerobot-train run: follow its dataset root
        cfg = json.loads(train_config.read_text())
        out["train_seed"] = cfg.get("seed")
        root = cfg.get("dataset", {}).get("root")
        if root and (Path(root) / "safegil" / "config.json").is_file():
            found = data_provenance(Path(root))
            out.update(method=found["method"], demonstrations=found["demonstrations"], dataset=found["dataset"])
    return out
