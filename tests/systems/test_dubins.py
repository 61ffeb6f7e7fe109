import math

import torch

from safegil_data.registry import make_system


def test_paper_defaults_and_a_known_step():
    car = make_system("dubins")
    assert car.dt == 0.1 and car.speed == 1.0 and car.u_high.tolist() == [1.0]
    x = torch.tensor([[0.0, 0.0, math.pi / 2]])
    nxt = car.step(x, torch.tensor([[1.0]]))
    torch.testing.assert_close(nxt, torch.tensor([[0.0, 0.1, math.pi / 2 + 0.1]]), atol=1e-6, rtol=0)


def test_heading_wraps_into_minus_pi_pi():
    car = make_system("dubins")
    nxt = car.step(torch.tensor([[0.0, 0.0, math.pi - 0.05]]), torch.tensor([[1.0]]))
    assert -math.pi <= nxt[0, 2].item() < math.pi
    torch.testing.assert_close(nxt[0, 2], torch.tensor(-math.pi + 0.05), atol=1e-5, rtol=0)
