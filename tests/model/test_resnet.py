import pytest

torch = pytest.importorskip("torch", reason="torch is the [train] extra: pip install -e '.[train]'")

from laserline.model.resnet import load_torchvision_state_dict, resnet  # noqa: E402


@pytest.mark.parametrize("depth,params", [(18, 11_176_512), (34, 21_284_672), (50, 23_508_032)])
def test_parameter_counts_match_torchvision_without_fc(depth, params):
    # torchvision's resnet18/34/50 have 11,689,512 / 21,797,672 / 25,557,032 parameters with fc
    assert sum(p.numel() for p in resnet(depth).parameters()) == params


def test_strides_and_channels():
    feats = resnet(50, 4)(torch.zeros(1, 4, 64, 96))
    assert [tuple(f.shape[1:]) for f in feats] == [(256, 16, 24), (512, 8, 12), (1024, 4, 6), (2048, 2, 3)]


def test_torchvision_named_state_dict_loads_and_the_reference_channel_gets_the_rgb_mean():
    torch.manual_seed(0)
    source = resnet(18, 3).state_dict()  # same names and shapes as torchvision's resnet18
    source["fc.weight"], source["fc.bias"] = torch.zeros(1000, 512), torch.zeros(1000)
    target = resnet(18, 4)
    assert load_torchvision_state_dict(target, source) == ["fc.bias", "fc.weight"]
    w = target.conv1.weight.detach()
    assert torch.equal(w[:, :3], source["conv1.weight"])
    assert torch.allclose(w[:, 3], source["conv1.weight"].mean(dim=1))
    assert torch.equal(target.layer4[1].bn2.running_var, source["layer4.1.bn2.running_var"])


def test_wrong_checkpoint_is_refused():
    with pytest.raises(ValueError, match="not a torchvision ResNet-50"):
        load_torchvision_state_dict(resnet(50), resnet(18).state_dict())
