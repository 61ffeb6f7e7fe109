import os

os.environ["SAFEGIL_QUIET"] = "1"
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import pytest  # noqa: E402
import torch  # noqa: E402

from safegil_data.scenes import Obstacle, Scene  # noqa: E402

torch.set_num_threads(2)


@pytest.fixture
def gen() -> torch.Generator:
    return torch.Generator().manual_seed(0)


@pytest.fixture
def four_cylinders() -> Scene:
    return Scene((Obstacle(3.0, 3.0, 1.0), Obstacle(7.0, 6.5, 1.2), Obstacle(3.5, 7.5, 0.8), Obstacle(7.5, 2.5, 0.7)),
                 bounds=((0.0, 10.0), (0.0, 10.0)), name="four")
