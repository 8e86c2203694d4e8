import torch

from skillpoint.policy.denoiser import DiTDenoiser


def test_output_shape_and_adaln_zero_start():
    torch.manual_seed(0)
    net = DiTDenoiser(action_dim=5, horizon=16, n_obs_tokens=8, d_model=32, n_layers=2, n_heads=4)
    x, k, obs = torch.randn(3, 16, 5), torch.randint(0, 100, (3,)), torch.randn(3, 8, 32)
    out = net(x, k, obs)
    assert out.shape == (3, 16, 5)
    # adaLN-Zero: the untrained network predicts exactly zero and every block is the identity.
    assert torch.count_nonzero(out) == 0


def test_every_input_reaches_the_output_after_a_step():
    torch.manual_seed(0)
    net = DiTDenoiser(action_dim=5, horizon=8, n_obs_tokens=4, d_model=32, n_layers=1, n_heads=2)
    opt = torch.optim.SGD(net.parameters(), lr=0.5)
    x, k, obs = torch.randn(4, 8, 5), torch.randint(0, 100, (4,)), torch.randn(4, 4, 32)
    for _ in range(3):
        opt.zero_grad()
        (net(x, k, obs) - torch.randn(4, 8, 5)).pow(2).mean().backward()
        opt.step()
    base = net(x, k, obs)
    assert not torch.allclose(base, net(x, (k + 50) % 100, obs))  # diffusion step
    assert not torch.allclose(base, net(x, k, obs + 1.0))  # observation tokens
    assert not torch.allclose(base, net(x.flip(1), k, obs))  # the action tokens and their order
    assert not torch.allclose(
        base[0], net(x, k, torch.cat([obs[1:2], obs[1:]]))[0]
    )  # per-sample conditioning
