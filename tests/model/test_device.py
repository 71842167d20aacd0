"""model.device: torch's presence and the devices this machine has (the CLI's --device check)."""

import pytest

from laserline.model.device import check_device, torch_available


def test_torch_available_answers_without_importing_torch():
    import importlib.util

    assert torch_available() is (importlib.util.find_spec("torch") is not None)


@pytest.mark.parametrize(
    "device, problem", [("bogus", "is not a device"), ("meta", "runs on cpu or cuda"), ("cuda:99", "CUDA")]
)
def test_check_device_says_what_is_wrong(device, problem):
    pytest.importorskip("torch", reason="torch is the [train] extra")
    with pytest.raises(ValueError, match=problem):
        check_device(device)
    check_device("cpu")


def test_the_cli_shows_it_as_a_device_error(tiny_records, tmp_path):
    pytest.importorskip("torch", reason="torch is the [train] extra")
    from click.testing import CliRunner
    from laserline.cli import main

    r = CliRunner().invoke(
        main, ["train", "--records", str(tiny_records), "--out", str(tmp_path / "m"), "--device", "bogus"]
    )
    assert r.exit_code == 2
    assert "Invalid value for --device: 'bogus' is not a device (cpu, cuda, cuda:1, ...)" in r.output
    assert not (tmp_path / "m").exists()
