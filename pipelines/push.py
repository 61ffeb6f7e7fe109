"""Stage `push`: publish a dataset to the Hugging Face hub with safegil's card, metadata and recording intact.

``LeRobotDataset.push_to_hub`` uploads the folder and then replaces README.md with lerobot's template card, which
drops safegil's hyperparameters and tags. This does what it does otherwise (create the repo, upload the folder,
tag the codebase version so ``LeRobotDataset(repo_id)`` finds it) and keeps the card safegil wrote.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from pipelines._cli import one_line_errors
from safegil_data.dataset_files import check_dataset
from safegil_data.errors import SafegilError, check_repo_id


@dataclass(frozen=True)
class PushConfig:
    dataset: Path
    repo_id: str
    private: bool = False
    branch: str | None = None

    def __post_init__(self) -> None:
        check_dataset(self.dataset)
        check_repo_id(self.repo_id)
        if not (self.dataset / "README.md").is_file():
            raise SafegilError(f"{str(self.dataset)!r} has no README.md dataset card; `safegil collect` writes one")


def run(config: PushConfig, api=None) -> str:
    """Upload and tag; returns the dataset's hub URL. ``api``: an ``HfApi`` (a fake one in tests)."""
    if api is None:
        import os

        if os.environ.get("HF_HUB_OFFLINE") == "1":
            raise SafegilError("HF_HUB_OFFLINE=1 is set: pushing needs the hub (run with HF_HUB_OFFLINE=0)")
        from huggingface_hub import HfApi

        api = HfApi()
    from huggingface_hub.errors import RevisionNotFoundError

    api.create_repo(repo_id=config.repo_id, private=config.private, repo_type="dataset", exist_ok=True)
    if config.branch:
        api.create_branch(repo_id=config.repo_id, branch=config.branch, repo_type="dataset", exist_ok=True)
    api.upload_folder(repo_id=config.repo_id, folder_path=str(config.dataset), repo_type="dataset",
                      revision=config.branch, ignore_patterns=["images/", ".*"])
    version = check_dataset(config.dataset).get("codebase_version", "v3.0")  # what lerobot's loader looks for
    with contextlib.suppress(RevisionNotFoundError):
        api.delete_tag(config.repo_id, tag=version, repo_type="dataset")
    api.create_tag(config.repo_id, tag=version, revision=config.branch, repo_type="dataset")
    return f"https://huggingface.co/datasets/{config.repo_id}"


@one_line_errors
def push_command(
    dataset: Annotated[Path, typer.Argument(help="A dataset made by `safegil collect`.")],
    repo_id: Annotated[str, typer.Option(help="Hub repo id, namespace/name.")],
    private: Annotated[bool, typer.Option(help="Create the repo private.")] = False,
    branch: Annotated[str | None, typer.Option(help="Push to this branch (created if missing).")] = None,
) -> None:
    """Publish a dataset to the Hugging Face hub with safegil's dataset card (needs HF_HUB_OFFLINE=0 and a token)."""
    url = run(PushConfig(dataset=dataset, repo_id=repo_id, private=private, branch=branch))
    typer.echo(f"pushed {dataset} to {url}")
