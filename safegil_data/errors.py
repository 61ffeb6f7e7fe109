"""The one exception type the CLI turns into a one-line message."""


class SafegilError(ValueError):
    """Bad input from a user: the message names the bad value and what is allowed."""


def check_device(device: str) -> None:
    """cpu, or cuda where torch sees a GPU (checked without importing torch for cpu)."""
    if device not in ("cpu", "cuda"):
        raise SafegilError(f"device={device!r} must be cpu or cuda")
    if device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise SafegilError("device='cuda' asked for, but torch sees no CUDA device; use --device cpu")


def check_repo_id(repo_id: str) -> None:
    """The Hugging Face hub's repo-id rules (``namespace/name``, letters, digits, ``-_.``), checked up front."""
    from huggingface_hub.errors import HFValidationError
    from huggingface_hub.utils import validate_repo_id

    try:
        validate_repo_id(repo_id)
    except HFValidationError:
        raise SafegilError(f"repo id {repo_id!r} is not a valid hub repo id: 'namespace/name' (or 'name'), at most "
                           "96 characters of letters, digits, '-', '_' and '.', no '--' or '..', not starting or "
                           "ending with '-' or '.'") from None
