import numpy as np
import torch

from skillpoint.policy.normalizer import MinMaxNormalizer


def test_round_trip_and_range():
    rng = np.random.default_rng(0)
    data = rng.normal(3.0, 2.0, (100, 4)).astype(np.float32)
    data[:, 2] = 0.25  # a constant dimension
    norm = MinMaxNormalizer({"x": {"min": data.min(0), "max": data.max(0)}})
    x = torch.from_numpy(data)
    y = norm.normalize("x", x)
    torch.testing.assert_close(y[:, [0, 1, 3]].min(0).values, torch.full((3,), -1.0))
    torch.testing.assert_close(y[:, [0, 1, 3]].max(0).values, torch.full((3,), 1.0))
    assert torch.all(y[:, 2] == 0.0)  # centred, not divided by a zero range
    torch.testing.assert_close(norm.unnormalize("x", y), x, atol=1e-5, rtol=1e-6)
    # The statistics survive a trip through JSON.
    again = MinMaxNormalizer(norm.to_dict())
    torch.testing.assert_close(again.normalize("x", x), y)


def test_stats_are_not_in_the_state_dict():
    norm = MinMaxNormalizer({"x": {"min": [0.0], "max": [1.0]}})
    assert norm.state_dict() == {}
