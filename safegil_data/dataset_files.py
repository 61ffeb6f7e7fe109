"""A LeRobot dataset root checked on disk, without importing lerobot: what stages read before heavy work."""

from __future__ import annotations

import json
from pathlib import Path

from safegil_data.errors import SafegilError

SAFEGIL_DIR = "safegil"  # inside a dataset root: resolved config, Rerun recording, summary
RECORDING = "recording.rrd"


def _json(path: Path):
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise SafegilError(f"{str(path)!r} is not valid JSON ({err})") from None


def check_dataset(root: Path) -> dict:
    """The dataset's meta/info.json, once its metadata and every parquet file it needs read as what they claim."""
    import pyarrow.parquet as pq

    root = Path(root)
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise SafegilError(f"{str(root)!r} is not a LeRobot dataset (no meta/info.json)")
    info = _json(info_path)
    if not isinstance(info, dict) or not isinstance(info.get("features"), dict):
        raise SafegilError(f"{str(info_path)!r} has no 'features': not a LeRobot dataset's info.json")
    data = sorted((root / "data").rglob("*.parquet"))
    episodes = sorted((root / "meta" / "episodes").rglob("*.parquet"))
    if not data or not episodes:
        missing = "data/" if not data else "meta/episodes/"
        raise SafegilError(f"dataset {str(root)!r} has no parquet files under {missing}: it is incomplete")
    for path in (*data, *episodes, root / "meta" / "tasks.parquet"):
        try:
            pq.read_metadata(path)
        except (OSError, ValueError) as err:
            raise SafegilError(f"{str(path)!r} is not a readable parquet file ({str(err).splitlines()[0]})") from None
    return info


def safegil_config(root: Path) -> dict:
    """safegil/config.json of a dataset made by `safegil collect`; {} for other LeRobot datasets."""
    path = Path(root) / SAFEGIL_DIR / "config.json"
    return _json(path) if path.is_file() else {}
