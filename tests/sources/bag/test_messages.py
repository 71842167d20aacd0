"""ROS message decoding (sources/bag/messages.py) on messages built from the ROS2 definitions:
every encoding REP 118 and image_transport name, padded rows, big-endian pixels, REP 117 scans."""

from __future__ import annotations

import struct

import cv2
import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from laserline.sources.bag.messages import (
    MessageError,
    camera_model,
    decode_colour,
    decode_depth,
    header_of_raw,
    scan_message,
)

TS = get_typestore(Stores.ROS2_HUMBLE)
Header = TS.types["std_msgs/msg/Header"]
Time = TS.types["builtin_interfaces/msg/Time"]
Image = TS.types["sensor_msgs/msg/Image"]
CompressedImage = TS.types["sensor_msgs/msg/CompressedImage"]
LaserScan = TS.types["sensor_msgs/msg/LaserScan"]
CameraInfo = TS.types["sensor_msgs/msg/CameraInfo"]
RegionOfInterest = TS.types["sensor_msgs/msg/RegionOfInterest"]

HDR = Header(stamp=Time(sec=12, nanosec=345), frame_id="cam")
RGB = np.random.default_rng(0).integers(0, 256, (5, 7, 3), dtype=np.uint8)


def _image(array: np.ndarray, encoding: str, pad: int = 0, big: bool = False) -> object:
    h, w = array.shape[:2]
    a = array.astype(array.dtype.newbyteorder(">" if big else "<"))
    rows = a.reshape(h, -1).view(np.uint8)
    step = rows.shape[1] + pad
    data = np.zeros((h, step), np.uint8)
    data[:, : rows.shape[1]] = rows
    return Image(header=HDR, height=h, width=w, encoding=encoding, is_bigendian=int(big), step=step, data=data.ravel())


@pytest.mark.parametrize(
    "encoding,array",
    [
        ("rgb8", RGB),
        ("bgr8", RGB[..., ::-1]),
        ("rgba8", np.dstack([RGB, np.full(RGB.shape[:2], 9, np.uint8)])),
        ("bgra8", np.dstack([RGB[..., ::-1], np.full(RGB.shape[:2], 9, np.uint8)])),
    ],
)
def test_colour_encodings_with_padded_rows(encoding, array):
    np.testing.assert_array_equal(decode_colour(_image(np.ascontiguousarray(array), encoding, pad=3)), RGB)


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8"])
def test_colour_without_the_last_rows_padding_and_in_its_own_memory(encoding):
    array = RGB if encoding == "rgb8" else np.ascontiguousarray(RGB[..., ::-1])
    m = _image(array, encoding, pad=3)
    m.data = m.data[:-3]  # a writer may leave the last row's padding out: every pixel is still there
    np.testing.assert_array_equal(decode_colour(m), RGB)
    m = _image(array, encoding)
    got = decode_colour(m)
    got[0, 0] = 255 - got[0, 0]  # the decoded image is its own: writing it leaves the message as it was
    assert not np.shares_memory(got, m.data) and got.flags.c_contiguous
    np.testing.assert_array_equal(decode_colour(m), RGB)


def test_mono8_and_unknown_encoding():
    grey = RGB[..., 0]
    np.testing.assert_array_equal(decode_colour(_image(np.ascontiguousarray(grey), "mono8")), np.dstack([grey] * 3))
    with pytest.raises(MessageError, match="'yuv422' is not supported"):
        decode_colour(_image(RGB, "yuv422"))


def test_short_data_is_refused():
    m = _image(RGB, "rgb8")
    m.data = m.data[:-10]
    with pytest.raises(MessageError, match="do not hold"):
        decode_colour(m)


@pytest.mark.parametrize("fmt,ext", [("jpeg", ".png"), ("rgb8; jpeg compressed bgr8", ".png"), ("png", ".png")])
def test_compressed_colour(fmt, ext):
    ok, buf = cv2.imencode(ext, RGB[..., ::-1])
    assert ok
    m = CompressedImage(header=HDR, format=fmt, data=buf.ravel())
    np.testing.assert_array_equal(decode_colour(m), RGB)  # lossless PNG whatever the name says


@pytest.mark.parametrize("big", [False, True])
def test_depth_16uc1_millimetres_zero_invalid(big):
    mm = np.array([[0, 1000, 2500], [65535, 1, 0]], np.uint16)
    d = decode_depth(_image(mm, "16UC1", pad=2, big=big))
    np.testing.assert_allclose(d, mm / 1000.0, rtol=1e-7)
    assert d.dtype == np.float32 and d[0, 0] == 0


def test_depth_32fc1_nan_and_inf_invalid():
    m = np.array([[np.nan, 1.5, np.inf], [-np.inf, -1.0, 0.25]], np.float32)
    d = decode_depth(_image(m, "32FC1", big=True))
    np.testing.assert_array_equal(d, [[0, 1.5, 0], [0, 0, 0.25]])


def test_compressed_depth():
    mm = np.array([[0, 1234], [5000, 65535]], np.uint16)
    ok, png = cv2.imencode(".png", mm)
    m = CompressedImage(
        header=HDR,
        format="16UC1; compressedDepth png",
        data=np.frombuffer(struct.pack("<iff", 0, 0, 0) + png.tobytes(), np.uint8),
    )
    np.testing.assert_allclose(decode_depth(m), mm / 1000.0, rtol=1e-7)
    # 32FC1: inverse depth quantised, depth = a / (v - b)
    a, b = 100.0, -10.0
    v = np.array([[0, 40], [90, 190]], np.uint16)
    ok, png = cv2.imencode(".png", v)
    m = CompressedImage(
        header=HDR,
        format="32FC1; compressedDepth png",
        data=np.frombuffer(struct.pack("<iff", 0, a, b) + png.tobytes(), np.uint8),
    )
    np.testing.assert_allclose(decode_depth(m), [[0, 2.0], [1.0, 0.5]], rtol=1e-6)


def _scan(n: int, **kw) -> object:
    f = dict(
        header=HDR,
        angle_min=-1.0,
        angle_max=-1.0 + 0.01 * (n - 1),
        angle_increment=0.01,
        time_increment=1e-4,
        scan_time=0.025,
        range_min=0.1,
        range_max=10.0,
        ranges=np.full(n, 2.0, np.float32),
        intensities=np.zeros(0, np.float32),
    )
    f.update(kw)
    return LaserScan(**f)


def test_scan_rep117():
    r = np.array([2.0, np.inf, -np.inf, np.nan, 0.05, 11.0, 10.0, 0.1], np.float32)
    s = scan_message(_scan(len(r), ranges=r))
    np.testing.assert_array_equal(np.isfinite(s.ranges_m), [1, 0, 0, 0, 0, 0, 1, 1])
    assert s.nan_count == 1 and s.stamp_ns == 12_000_000_345
    np.testing.assert_allclose(s.ray_offsets_s, 1e-4 * np.arange(8))
    np.testing.assert_allclose(s.angles_rad, -1.0 + 0.01 * np.arange(8))
    p = s.points_laser()
    np.testing.assert_allclose(p[0], [2 * np.cos(-1.0), 2 * np.sin(-1.0), 0])


def test_scan_angles_must_fit_ranges():
    with pytest.raises(MessageError, match="make 11 beams, the message has 20 ranges"):
        scan_message(_scan(20, angle_max=-1.0 + 0.1))
    with pytest.raises(MessageError, match="not a beam grid"):
        scan_message(_scan(5, angle_increment=0.0))


def _info(**kw) -> object:
    f = dict(
        header=HDR,
        height=5,
        width=7,
        distortion_model="plumb_bob",
        d=np.array([0.1, -0.2, 0.001, 0.002, 0.03]),
        k=np.array([100.0, 0, 3, 0, 101, 2, 0, 0, 1]),
        r=np.eye(3).ravel(),
        p=np.array([90.0, 0, 3.5, 0, 0, 91, 2.5, 0, 0, 0, 1, 0]),
        binning_x=0,
        binning_y=0,
        roi=RegionOfInterest(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
    )
    f.update(kw)
    return CameraInfo(**f)


def test_camera_info():
    m = camera_model(_info())
    assert (m.camera.fx, m.camera.fy, m.camera.cx, m.camera.cy, m.camera.width) == (100, 101, 3, 2, 7)
    assert m.distortion == (0.1, -0.2, 0.001, 0.002, 0.03) and m.distorted and m.frame_id == "cam"
    r = camera_model(_info(), rectified=True)
    assert (r.camera.fx, r.camera.cx) == (90, 3.5) and not r.distorted
    assert not camera_model(_info(d=np.zeros(0))).distorted
    with pytest.raises(MessageError, match="equidistant"):
        camera_model(_info(distortion_model="equidistant", d=np.array([0.1, 0, 0, 0.0])))
    with pytest.raises(MessageError, match="binning"):
        camera_model(_info(binning_x=2))


def test_header_of_raw_both_serialisations():
    m = _image(RGB, "rgb8")
    assert header_of_raw(bytes(TS.serialize_cdr(m, "sensor_msgs/msg/Image")), True) == (12_000_000_345, "cam")
    ts1 = get_typestore(Stores.ROS1_NOETIC)
    Image1 = ts1.types["sensor_msgs/msg/Image"]
    H1 = ts1.types["std_msgs/msg/Header"]
    m1 = Image1(
        header=H1(seq=7, stamp=ts1.types["builtin_interfaces/msg/Time"](sec=12, nanosec=345), frame_id="cam"),
        height=m.height,
        width=m.width,
        encoding="rgb8",
        is_bigendian=0,
        step=m.step,
        data=m.data,
    )
    assert header_of_raw(bytes(ts1.serialize_ros1(m1, "sensor_msgs/msg/Image")), False) == (12_000_000_345, "cam")


def test_full_circle_scans_with_a_seam():
    """An RPLidar's 720 beams from -179 to 180 degrees (a seam of two increments, as the real
    rplidar_scan_only.bag's driver writes them) and a 0 .. 2 pi scan both go all round; a 270
    degree fan does not; the beams' points follow their angles however the span is given."""
    from laserline.sources.bag.messages import is_full_circle

    inc = float(np.float32(np.radians(359.0) / 719))
    rp = scan_message(_scan(720, angle_min=np.radians(-179.0), angle_max=np.pi, angle_increment=inc))
    assert rp.full_circle and is_full_circle(inc, 720)
    two_pi = scan_message(_scan(360, angle_min=0.0, angle_max=np.radians(359), angle_increment=np.radians(1)))
    assert two_pi.full_circle
    fan = scan_message(
        _scan(1081, angle_min=np.radians(-135), angle_max=np.radians(135), angle_increment=np.radians(0.25))
    )
    assert not fan.full_circle
    p = two_pi.points_laser()
    np.testing.assert_allclose(p[270], [0.0, -2.0, 0.0], atol=1e-9)  # 270 degrees: to the right (-y)
    np.testing.assert_allclose(p[90], [0.0, 2.0, 0.0], atol=1e-9)


def test_rplidar_fixture_scan_goes_all_round(tmp_path):
    import shutil

    from rosbags.highlevel import AnyReader

    from ...conftest import shared_path

    bag = tmp_path / "rp.bag"
    shutil.copyfile(shared_path("fixtures", "bags", "rplidar_scan_only.bag"), bag)
    with AnyReader([bag]) as r:
        c, _, raw = next(iter(r.messages()))
        s = scan_message(r.deserialize(raw, c.msgtype))
    assert len(s.ranges_m) == 720 and s.full_circle
