"""laserline.core.frame: the Frame every reader returns, the FrameSource protocol, clean_depth."""

import numpy as np
import pytest

from laserline.core.frame import Frame, FrameSource, clean_depth, rgb_from_bgr
from laserline.geometry.camera import PinholeCamera

CAM = PinholeCamera(50.0, 50.0, 15.5, 11.5, 32, 24)


def frame(**over):
    fields = dict(
        frame_id="f",
        scene="s",
        rgb=np.zeros((24, 32, 3), np.uint8),
        depth_m=np.ones((24, 32), np.float32),
        raw_depth_m=np.ones((24, 32), np.float32),
        camera=CAM,
    )
    fields.update(over)
    return Frame(**fields)


class TestCleanDepth:
    def test_non_finite_and_negative_become_missing(self):
        d, bad = clean_depth(np.array([[1.0, np.nan, np.inf], [-np.inf, -2.0, 0.0]]))
        assert d.dtype == np.float32 and bad == 4
        assert d.tolist() == [[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]

    def test_clean_input_is_unchanged(self):
        d, bad = clean_depth(np.full((3, 3), 2.5))
        assert bad == 0 and (d == 2.5).all()


class TestFrame:
    def test_valid_is_where_the_sensor_measured(self):
        raw = np.ones((24, 32), np.float32)
        raw[0, 0] = 0
        f = frame(raw_depth_m=raw)
        assert f.valid.sum() == 24 * 32 - 1 and not f.valid[0, 0]

    def test_shapes_and_dtypes_are_checked(self):
        with pytest.raises(ValueError, match="rgb must be"):
            frame(rgb=np.zeros((24, 31, 3), np.uint8))
        with pytest.raises(ValueError, match="depth_m must be"):
            frame(depth_m=np.ones((24, 32)))  # float64
        with pytest.raises(ValueError, match="laser_points and T_cam_laser come together"):
            frame(laser_points=np.zeros((5, 3)))

    def test_frozen(self):
        with pytest.raises(AttributeError):
            frame().frame_id = "g"


def test_every_reader_is_a_frame_source(synth_set, tmp_path):
    from laserline.sources.kitti.reader import KittiFrameSource
    from laserline.sources.nyu.raw_reader import RawFrameSource
    from laserline.sources.nyu.reader import NyuLabeled

    nyu = NyuLabeled(synth_set / "nyu_depth_v2_labeled.mat")
    for source in (nyu, RawFrameSource([]), KittiFrameSource(tmp_path, [])):
        assert isinstance(source, FrameSource)
    sub = nyu.subset([3, 1])
    assert [sub.frame_id(i) for i in range(len(sub))] == ["00004", "00002"]
    f = sub.frame(1)
    assert isinstance(f, Frame) and f.frame_id == "00002" and f.depth_m.dtype == np.float32
    assert np.array_equal(f.depth_m, nyu.frame(1).depth_m)


@pytest.mark.parametrize("channels", [3, 4])
def test_rgb_from_bgr_is_the_reversed_channels_in_new_memory(channels):
    bgr = np.random.default_rng(1).integers(0, 256, (37, 53, channels), dtype=np.uint8)
    rgb = rgb_from_bgr(bgr)
    np.testing.assert_array_equal(rgb, bgr[..., 2::-1])
    assert rgb.shape == (37, 53, 3) and rgb.flags.c_contiguous and not np.shares_memory(rgb, bgr)
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        rgb_from_bgr(bgr[..., 0])


@pytest.mark.parametrize("dtype", [np.int8, np.int32, np.float64, ">u2", np.uint16, np.float32])
def test_rgb_from_bgr_of_other_types_and_empty_images(dtype):
    bgr = (np.random.default_rng(3).random((5, 6, 3)) * 100).astype(dtype)
    for image in (bgr, bgr[:0], bgr[:, ::2]):
        rgb = rgb_from_bgr(image)
        assert rgb.shape == image.shape and rgb.dtype.kind == image.dtype.kind and rgb.flags.c_contiguous
        np.testing.assert_array_equal(rgb, image[..., ::-1])
