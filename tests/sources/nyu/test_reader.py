import h5py
import numpy as np
import pytest
import scipy.io

from laserline.errors import InputFileError
from laserline.sources.nyu.reader import NyuLabeled, matlab_image, read_nyu_splits, write_labeled_mat, write_nyu_splits

from ...conftest import shared_path


def frames(n=2, h=480, w=640):
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        rgb = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
        rgb[0, -1] = [255, 0, 0]  # top-right pixel marks the orientation
        depth = np.tile(np.linspace(1, 5, w, dtype=np.float32), (h, 1)) + i
        raw = depth.copy()
        raw[:10] = 0
        out.append(
            dict(
                rgb=rgb,
                depth_m=depth,
                raw_depth_m=raw,
                accel=np.arange(4.0) + i,
                scene=f"office_{i:04d}",
                scene_type="office",
            )
        )
    return out


class TestLabeledMat:
    def test_round_trip_keeps_orientation(self, tmp_path):
        fr = frames()
        path = tmp_path / "nyu_depth_v2_labeled.mat"
        write_labeled_mat(path, fr)
        d = NyuLabeled(path)
        assert len(d) == 2
        f = d.frame(1)
        assert f.rgb.shape == (480, 640, 3) and np.array_equal(f.rgb, fr[1]["rgb"])
        assert tuple(f.rgb[0, -1]) == (255, 0, 0)  # not mirrored, not rotated
        assert np.array_equal(f.depth_m, fr[1]["depth_m"]) and np.array_equal(f.raw_depth_m, fr[1]["raw_depth_m"])
        assert f.scene == "office_0001" and d.scene_type(1) == "office" and f.frame_id == "00002"
        assert d.accel(1) == pytest.approx([1, 2, 3, 4])
        sub = d.subset([1])
        assert len(sub) == 1 and sub.frame_id(0) == "00002" and np.array_equal(sub.frame(0).rgb, f.rgb)

    def test_non_finite_depth_becomes_missing_and_is_flagged(self, tmp_path):
        fr = frames()
        fr[0]["depth_m"][0, :3] = [np.nan, np.inf, -1.0]
        path = tmp_path / "nyu_depth_v2_labeled.mat"
        write_labeled_mat(path, fr)
        f = NyuLabeled(path).frame(0)
        assert (f.depth_m[0, :3] == 0).all() and np.isfinite(f.depth_m).all()
        assert "depth_not_finite" in f.flags and "depth_not_finite" not in NyuLabeled(path).frame(1).flags

    def test_layout_is_matlab_v73(self, tmp_path):
        path = tmp_path / "x.mat"
        write_labeled_mat(path, frames())
        head = path.read_bytes()[:128]
        assert head.startswith(b"MATLAB 7.3 MAT-file") and head[124:128] == b"\x00\x02IM"
        with h5py.File(path, "r") as f:
            assert f["images"].shape == (2, 3, 640, 480)
            assert f["depths"].shape == (2, 640, 480) and f["accelData"].shape == (4, 2)
            assert f["images"].attrs["MATLAB_class"] == b"uint8"
            assert f["scenes"].attrs["MATLAB_class"] == b"cell"
            ref = f["scenes"][0, 0]
            assert f[ref].dtype == np.uint16 and f[ref].shape == (len("office_0000"), 1)

    def test_not_a_mat_file(self, tmp_path):
        p = tmp_path / "junk.mat"
        p.write_bytes(b"hello, not hdf5")
        with pytest.raises(InputFileError, match="junk.mat.*not a MATLAB v7.3"):
            NyuLabeled(p)

    def test_v5_mat_is_named(self, tmp_path):
        p = tmp_path / "v5.mat"
        scipy.io.savemat(p, {"depths": np.zeros((2, 2))})
        with pytest.raises(InputFileError, match="MATLAB v5"):
            NyuLabeled(p)

    def test_missing_depths(self, tmp_path):
        p = tmp_path / "m.mat"
        with h5py.File(p, "w") as f:
            f.create_dataset("images", data=np.zeros((1, 3, 640, 480), np.uint8))
        with pytest.raises(InputFileError, match="depths missing"):
            NyuLabeled(p)

    def test_wrong_shapes(self, tmp_path):
        p = tmp_path / "s.mat"
        with h5py.File(p, "w") as f:
            f.create_dataset("images", data=np.zeros((2, 3, 640, 480), np.uint8))
            f.create_dataset("depths", data=np.zeros((2, 480, 640), np.float32))  # transposed wrongly
        with pytest.raises(InputFileError, match="'depths' has shape"):
            NyuLabeled(p)

    def test_truncated_file(self, tmp_path):
        p = tmp_path / "t.mat"
        write_labeled_mat(p, frames(1))
        data = p.read_bytes()
        p.write_bytes(data[: len(data) // 3])
        with pytest.raises(InputFileError, match="t.mat"):
            d = NyuLabeled(p)
            d.frame(0)

    def test_index_out_of_range(self, tmp_path):
        p = tmp_path / "i.mat"
        write_labeled_mat(p, frames(1))
        with pytest.raises(IndexError, match="outside 0..0"):
            NyuLabeled(p).frame(1)

    def test_missing_file(self, tmp_path):
        with pytest.raises(InputFileError, match="file not found"):
            NyuLabeled(tmp_path / "nope.mat")


class TestSplits:
    def test_real_split_file(self):
        s = read_nyu_splits(shared_path("fixtures", "nyu", "splits.mat"), 1449)
        assert len(s["train"]) == 795 and len(s["test"]) == 654
        assert s["test"][0] == 0  # labeled frame 1 is a test frame; indices become 0-based
        assert np.union1d(s["train"], s["test"]).tolist() == list(range(1449))

    def test_round_trip(self, tmp_path):
        write_nyu_splits(tmp_path / "s.mat", np.array([0, 2]), np.array([1]))
        s = read_nyu_splits(tmp_path / "s.mat", 3)
        assert s["train"].tolist() == [0, 2] and s["test"].tolist() == [1]

    def test_index_beyond_the_labeled_set(self, tmp_path):
        write_nyu_splits(tmp_path / "s.mat", np.array([0, 5]), np.array([1]))
        with pytest.raises(InputFileError, match="trainNdxs holds index 6 but the labeled set has 3 frames"):
            read_nyu_splits(tmp_path / "s.mat", 3)

    def test_overlap_and_missing_variable(self, tmp_path):
        write_nyu_splits(tmp_path / "o.mat", np.array([0, 1]), np.array([1]))
        with pytest.raises(InputFileError, match="overlap"):
            read_nyu_splits(tmp_path / "o.mat")
        scipy.io.savemat(tmp_path / "m.mat", {"trainNdxs": np.array([[1]])})
        with pytest.raises(InputFileError, match="testNdxs missing"):
            read_nyu_splits(tmp_path / "m.mat")


@pytest.mark.parametrize(
    "shape,dtype",
    [
        ((3, 64, 48), np.uint8),  # NYU's images, (C, W, H)
        ((64, 48), np.float32),  # depths
        ((64, 48), np.float64),
        ((1, 5, 7), np.uint16),
        ((4, 6, 3), np.float32),
        ((5, 6, 7), np.uint8),  # more channels than OpenCV's merge is asked for: numpy's copy
        ((64, 48), np.int64),  # a type cv2.transpose does not take
        ((64, 48), bool),
        ((1, 1), np.float32),
        ((0, 5), np.float32),  # empty: numpy's copy (OpenCV gives None)
        ((3, 0, 4), np.uint8),
    ],
)
def test_matlab_image_is_the_transposed_copy(shape, dtype):
    stored = (np.random.default_rng(2).random(shape) * 200).astype(dtype)
    for a in (stored, stored[..., ::2]):  # and a strided view
        got = matlab_image(a)
        want = np.ascontiguousarray(a.T)
        assert got.shape == want.shape and got.dtype == want.dtype and got.flags.c_contiguous
        np.testing.assert_array_equal(got, want)
