"""The corridor hint channel: where the coarse cost-to-go says short routes run."""
from __future__ import annotations

import numpy as np
import torch

from cprpn.data.encoding import encode_input
from cprpn.data.hint import corridor_hint
from cprpn.models.checkpoint import widen_input
from cprpn.models.cprpn import build_model


def _wall_with_door(n: int = 64, door_row: int = 50) -> np.ndarray:
    """A vertical wall down the middle with one door near the bottom."""
    free = np.ones((n, n), bool)
    free[:, n // 2 - 1:n // 2 + 1] = False
    free[door_row - 3:door_row + 3, n // 2 - 1:n // 2 + 1] = True
    return free


def test_hint_follows_the_detour_through_the_door():
    free = _wall_with_door()
    start, goal = (10.0, 10.0), (53.0, 10.0)  # same row, wall between, door at row 50
    h = corridor_hint(free, start, goal)
    assert h.shape == free.shape and h.dtype == np.float32
    assert h.max() <= 1.0 and h.min() >= 0.0
    assert (h[~free] == 0).all()
    # the door carries the route; the straight line through the wall's neighbourhood does not
    assert h[50, 32] > 0.5
    assert h[2, 29] < 0.1 and h[10, 29] < h[50, 32] / 2
    # start and goal lie on the coarse optimal route
    assert h[10, 10] > 0.8 and h[10, 53] > 0.8


def test_hint_is_zero_when_start_and_goal_are_disconnected():
    free = np.ones((48, 48), bool)
    free[:, 22:26] = False
    assert not corridor_hint(free, (5.0, 5.0), (40.0, 5.0)).any()


def test_three_channel_input_and_two_channel_default():
    free = _wall_with_door()
    x2 = encode_input(free, (10.0, 10.0), (53.0, 10.0))
    x3 = encode_input(free, (10.0, 10.0), (53.0, 10.0), channels=3)
    assert x2.shape == (2, 64, 64) and x3.shape == (3, 64, 64)
    assert np.array_equal(x3[:2], x2)
    assert np.array_equal(x3[2], corridor_hint(free, (10.0, 10.0), (53.0, 10.0)))


def test_widen_input_keeps_the_function_until_training():
    torch.manual_seed(0)
    old, new = build_model("tiny").eval(), build_model("tiny-hint").eval()
    widen_input(new, old)
    x = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        assert torch.allclose(old(x[:, :2]), new(x), atol=1e-6)
        x[:, 2] += 5.0  # the hint channel has no effect yet
        assert torch.allclose(old(x[:, :2]), new(x), atol=1e-6)
