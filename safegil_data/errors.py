"""The one exception type the CLI turns into a one-line message."""


class SafegilError(ValueError):
    """Bad input from a user: the message names the bad value and what is allowed."""


def check_device(device: str) -> str:
    """The device a run computes on: cpu, cuda where torch sees a GPU, or auto (cuda if there is one, else cpu).
    Returns the resolved name (cpu is checked without importing torch)."""
    if device not in ("auto", "cpu", "cuda"):
        raise SafegilError(f"device={device!r} must be auto, cpu or cuda")
    if device == "cpu":
        return device
    import torch

    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if not torch.cuda.is_available():
        raise SafegilError("device='cuda' asked for, but torch sees no CUDA device; use --device cpu")
    return device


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
