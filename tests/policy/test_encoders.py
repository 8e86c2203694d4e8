import torch
from torch import nn

from skillpoint.policy.encoders import BasicBlock, ObservationEncoder, ResNet18GN, SpatialKeypoints
from skillpoint.policy.normalizer import MinMaxNormalizer


def test_resnet18_layout_and_feature_map():
    net = ResNet18GN(width=8)
    blocks = [m for m in net.modules() if isinstance(m, BasicBlock)]
    assert len(blocks) == 8  # [2, 2, 2, 2]
    assert not any(isinstance(m, nn.BatchNorm2d) for m in net.modules())
    assert any(isinstance(m, nn.GroupNorm) for m in net.modules())
    out = net(torch.randint(0, 256, (2, 3, 84, 84), dtype=torch.uint8))
    assert out.shape == (2, 64, 3, 3)


def test_spatial_keypoints_find_a_peak():
    kp = SpatialKeypoints(n_cameras=1, channels=1, n_keypoints=1)
    with torch.no_grad():
        kp.weight.fill_(50.0)  # a sharp softmax over the single channel
    features = torch.zeros(1, 1, 1, 5, 9)
    features[0, 0, 0, 4, 0] = 1.0  # bottom-left cell
    xy = kp(features)
    assert xy.shape == (1, 1, 1, 2)
    torch.testing.assert_close(xy[0, 0, 0], torch.tensor([-1.0, 1.0]), atol=1e-3, rtol=0)


def test_crop_is_random_in_training_shared_over_frames_and_centred_in_eval(policy_config):
    cfg = policy_config(image_keys=("wrist", "front"), lowdim_keys=(), lowdim_dims=())
    enc = ObservationEncoder(cfg, MinMaxNormalizer({}), ResNet18GN(8))
    images = (
        torch.arange(32 * 32).reshape(1, 1, 1, 1, 32, 32).expand(4, 2, 2, 3, 32, 32)
    )  # (B, T, n, 3, H, W)
    torch.manual_seed(0)
    crops = enc.crop(images)
    assert crops.shape == (4, 2, 2, 3, 28, 28)
    assert torch.equal(crops[:, 0], crops[:, 1])  # the same crop for both frames
    corners = {int(c) for c in crops[..., 0, 0].flatten()}
    assert len(corners) > 1  # but not for every sample and camera
    enc.eval()
    assert int(enc.crop(images)[0, 0, 0, 0, 0, 0]) == 2 * 32 + 2
    tokens = enc({"wrist": images[:, :, 0].to(torch.uint8), "front": images[:, :, 1].to(torch.uint8)})
    assert tokens.shape == (4, 2 * 2, cfg.d_model)
