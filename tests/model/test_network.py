import math

import pytest

torch = pytest.importorskip("torch", reason="torch is the [train] extra: pip install -e '.[train]'")

from laserline.model.losses import bin_index, laserline_loss  # noqa: E402
from laserline.model.network import LaserlineNet, NetConfig  # noqa: E402


def test_output_is_k_bins_at_half_resolution():
    net = LaserlineNet(NetConfig(depth=18, bins=101)).eval()
    logits = net(torch.zeros(2, 3, 64, 96), torch.ones(2, 1, 64, 96))
    assert logits.shape == (2, 101, 32, 48)
    rgb_only = LaserlineNet(NetConfig(depth=18, use_reference=False)).eval()
    assert rgb_only(torch.zeros(1, 3, 64, 96)).shape == (1, 101, 32, 48)


def test_global_skip_adds_the_expected_residual_to_the_reference():
    net = LaserlineNet(NetConfig(depth=18, bins=3, bin_min=-1.0, bin_max=1.0))
    logits = torch.tensor([[[[0.0]], [[0.0]], [[math.log(2.0)]]]])  # softmax (1/4, 1/4, 1/2)
    assert net.expected(logits).item() == pytest.approx(0.25)  # -1 * 1/4 + 0 * 1/4 + 1 * 1/2
    assert net.depth(logits, torch.full((1, 1, 1, 1), 3.0)).item() == pytest.approx(3.25)
    off = LaserlineNet(NetConfig(depth=18, bins=3, bin_min=-1.0, bin_max=1.0, global_skip=False))
    assert off.depth(logits, None).item() == pytest.approx(0.25)


class TestLoss:
    centres = torch.tensor([-1.0, 0.0, 1.0])

    def test_bin_index(self):
        assert bin_index(torch.tensor([-5.0, -0.6, -0.4, 0.49, 0.51, 7.0]), self.centres).tolist() == [0, 0, 1, 1, 2, 2]

    def test_known_answer_on_hand_made_logits(self):
        logits = torch.log(torch.tensor([0.25, 0.25, 0.5])).view(1, 3, 1, 1).repeat(1, 1, 1, 2)
        target = torch.tensor([1.0, -1.0]).view(1, 1, 1, 2)
        valid = torch.tensor([True, True]).view(1, 1, 1, 2)
        out = laserline_loss(logits, target, valid, self.centres, alpha=1.0)
        ce = (-math.log(0.5) - math.log(0.25)) / 2
        l1 = (abs(0.25 - 1.0) + abs(0.25 + 1.0)) / 2  # the expected value is 0.25
        assert out["ce"].item() == pytest.approx(ce)
        assert out["l1"].item() == pytest.approx(l1)
        assert out["loss"].item() == pytest.approx(ce + l1)

    def test_invalid_pixels_do_not_count_and_switches(self):
        logits = torch.zeros(1, 3, 1, 2)
        target = torch.tensor([0.0, 100.0]).view(1, 1, 1, 2)
        valid = torch.tensor([True, False]).view(1, 1, 1, 2)
        out = laserline_loss(logits, target, valid, self.centres, classification=False)
        assert out["l1"].item() == pytest.approx(0.0) and out["ce"].item() == 0.0
        with pytest.raises(ValueError, match="at least one"):
            laserline_loss(logits, target, valid, self.centres, classification=False, regression=False)
