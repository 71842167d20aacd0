"""Prediction: a checkpoint on record sets, or on one image plus a laser scan file and intrinsics.

Depth is written as 16-bit PNG in millimetres (0 = none) with a colour visualisation beside it.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ..errors import InputFileError, LaserlineError
from ..geometry.camera import PinholeCamera, Size, resize_image
from ..geometry.combine import combined_reference, filtered_scans
from ..geometry.gravity import R_level_cam_from_gravity
from ..geometry.reference import ReferenceSpec
from ..geometry.scan import LaserScan, NoReturnsError
from ..outputs import make_output_dir, removed_if_failed, write_image
from ..records import RecordSet
from .data import RecordsDataset, to_tensors
from .train import check_records_match, checkpoint_reference_spec, load_checkpoint, reference_column

__all__ = ["median_refine", "predict_depth", "predict_records", "predict_image", "write_depth_png", "parse_intrinsics",
           "input_size", "input_reference", "input_combined_reference", "read_scan_files"]

SAME_GRAVITY_DEG = 0.1  # scan files of one image must agree on the camera's gravity this closely


def median_refine(depth: torch.Tensor, size: int = 5) -> torch.Tensor:
    """The paper's refinement: a size x size median filter on the predicted depth (B,1,H,W)."""
    pad = size // 2
    x = F.pad(depth, (pad, pad, pad, pad), mode="replicate")
    patches = x.unfold(2, size, 1).unfold(3, size, 1)
    return patches.reshape(*patches.shape[:4], -1).median(dim=-1).values


def predict_depth(net, item: dict, shape: tuple[int, int], refine: bool, device: str) -> np.ndarray:
    """One sample's depth (H, W) metres at the ground truth's resolution: the network's half-
    resolution prediction, bilinearly upsampled, then (optionally) median-refined.

    (Adding the upsampled residual to the full-resolution reference instead, to keep the
    reference's sharp edges, was measured worse: rms 0.491 against 0.481 in the synthetic
    ablation, where the reference's edges are wrong more often than they help.)"""
    ref = item["reference"][None].to(device)
    logits = net(item["rgb"][None].to(device), ref if net.config.use_reference else None)
    ref_half = F.interpolate(ref, size=logits.shape[-2:], mode="bilinear", align_corners=False)
    depth = F.interpolate(net.depth(logits, ref_half), size=shape, mode="bilinear", align_corners=False)
    if refine:
        depth = median_refine(depth)
    return depth[0, 0].cpu().numpy()


def predict_records(checkpoint: str | Path, records: str | Path, out: str | Path, refine: bool = True,
                    device: str = "cpu", limit: int | None = None) -> list[Path]:
    """Predicted depth of every sample at its full resolution as 16-bit PNG (millimetres) and a
    colour visualisation; returns the PNG paths."""
    net, meta = load_checkpoint(checkpoint, device)
    rs = RecordSet(records, verify=True)
    check_records_match(meta, rs, allow_other_laser=True)
    size = meta.get("records_expect", {}).get("size")
    data = RecordsDataset([records], size, None, verify=False, reference_column=reference_column(meta))
    out = Path(out)
    created = make_output_dir(out)
    paths = []
    with removed_if_failed(out, created), torch.no_grad():
        for i in range(len(data) if limit is None else min(limit, len(data))):
            s = rs.sample(i, ["frame_id", "depth"])
            d = predict_depth(net, data[i], s["depth"].shape, refine, device)
            paths.append(write_depth_png(out / f"{str(s['frame_id']).replace('/', '_')}.png", d))
    return paths


def write_depth_png(path: str | os.PathLike, depth_m: np.ndarray) -> Path:
    """Depth as a 16-bit PNG in millimetres, and ``<stem>_colour.png`` beside it; LaserlineError
    naming the path where either cannot be written."""
    from ..viz.previews import colorize_depth

    path = Path(path)
    write_image(path, np.clip(np.round(depth_m * 1000.0), 0, 65535).astype(np.uint16))
    write_image(path.with_name(path.stem + "_colour.png"), colorize_depth(depth_m, float(np.percentile(depth_m, 99)))[..., ::-1])
    return path


def parse_intrinsics(text: str, width: int, height: int) -> PinholeCamera:
    """``fx,fy,cx,cy`` in the image's pixels, or ``nyu`` (the NYU colour camera, scaled to the image)."""
    from ..geometry.camera import NYU_COLOR_CAMERA

    if text.strip().lower() == "nyu":
        nyu = NYU_COLOR_CAMERA
        if abs(width * nyu.height - height * nyu.width) > max(width, height) * 0.01 * nyu.height:
            raise LaserlineError(f"--intrinsics nyu: the NYU camera is {nyu.width}x{nyu.height} (4:3); a {width}x{height} "
                                 f"image is not a resized NYU frame (give fx,fy,cx,cy)")
        return nyu.resize(width, height)
    parts = text.split(",")
    if len(parts) != 4:
        raise LaserlineError(f"--intrinsics {text!r}: give fx,fy,cx,cy in pixels (4 numbers), or nyu")
    values = []
    for name, part in zip(("fx", "fy", "cx", "cy"), parts):
        try:
            values.append(float(part))
        except ValueError:
            raise LaserlineError(f"--intrinsics {text!r}: {name} {part.strip()!r} is not a number") from None
    fx, fy, cx, cy = values
    if not all(np.isfinite(values)) or fx <= 0 or fy <= 0:
        raise LaserlineError(f"--intrinsics {text!r}: focal lengths must be positive and every value finite")
    if not (0 <= cx < width and 0 <= cy < height):
        raise LaserlineError(f"--intrinsics {text!r}: the principal point ({cx:g}, {cy:g}) lies outside the "
                             f"{width}x{height} image")
    return PinholeCamera(fx, fy, cx, cy, width, height)


def input_size(meta: dict, image_size: Size) -> Size:
    """The size the checkpoint's network takes: its training records' resized copies, or the image's own."""
    size = meta.get("records_expect", {}).get("size")
    return Size.parse(size) if size else image_size


def input_reference(spec: ReferenceSpec, scan: LaserScan, gravity_cam: np.ndarray, camera: PinholeCamera,
                    size: Size) -> np.ndarray:
    """(h, w) float32 reference of a raw scan (NaN = no return) for the network's input ``size``,
    made by ``spec`` for ``camera`` (the full image's) resized: for a record's own scan, gravity
    and intrinsics it equals the record's reference at that size bit for bit."""
    return spec.make(scan, camera, R_level_cam_from_gravity(gravity_cam), (size,), full=False).resized[size]


def input_combined_reference(spec: ReferenceSpec, scans: list[LaserScan], gravity_cam: np.ndarray,
                             camera: PinholeCamera, size: Size) -> np.ndarray:
    """(h, w) float32 reference combining raw scans (NaN = no return; scans without a return
    left out) by geometry.combine's rule, made by ``spec`` at the network's input ``size``: for a
    record's own scans, gravity and intrinsics it equals the record's ``reference_combined`` at
    that size bit for bit. NoReturnsError where no scan has a return."""
    filtered = filtered_scans(spec, scans)
    R = R_level_cam_from_gravity(gravity_cam)
    return combined_reference(spec, filtered, camera, R, (size,), full=False).resized[size]


def read_scan_files(paths: list[str | os.PathLike]) -> tuple[list[LaserScan], np.ndarray]:
    """(scans, gravity) of one image's scan files: they must agree on the camera's gravity
    (within SAME_GRAVITY_DEG; the first file's is used). InputFileError naming the file."""
    from ..datasets.scan_file import read_scan_file
    from ..geometry.gravity import angle_between_deg

    scans, gravity = [], None
    for path in paths:
        scan, g = read_scan_file(path)
        if gravity is None:
            gravity = g
        elif not angle_between_deg(g, gravity) <= SAME_GRAVITY_DEG:
            raise InputFileError(path, f"its gravity_cam is {angle_between_deg(g, gravity):.2f} deg from {paths[0]}'s; "
                                       f"the scans of one image share the camera's gravity")
        scans.append(scan)
    return scans, gravity


def _scan_error(paths: list, problem: str) -> LaserlineError:
    if len(paths) == 1:
        return InputFileError(paths[0], problem)
    return LaserlineError(f"--scan {', '.join(map(str, paths))}: {problem}")


def predict_image(checkpoint: str | os.PathLike, image: str | os.PathLike,
                  scan_file: str | os.PathLike | list[str | os.PathLike],
                  intrinsics: str | PinholeCamera, out: str | os.PathLike, refine: bool = True,
                  device: str = "cpu", combine_lasers: bool = False) -> Path:
    """One image plus its laser scan: the reference is made by the training records' own
    ReferenceSpec (median filter, interpolation, extrusion along gravity, clipping, rendered at
    the checkpoint's input size; equal to a record's reference for that record's scan), the depth
    predicted and written at the image's resolution to ``out`` (a .png path or a folder).

    With ``combine_lasers``, ``scan_file`` may be several scan files (lasers at several heights
    over the same image): one reference is made from all of them (geometry.combine), equal to a
    record's ``reference_combined`` for that record's scans."""
    import cv2

    paths = [scan_file] if isinstance(scan_file, (str, os.PathLike)) else list(scan_file)
    if not paths:
        raise LaserlineError("give a laser scan file (--scan)")
    if len(paths) > 1 and not combine_lasers:
        raise LaserlineError(f"{len(paths)} scan files: give --combine-lasers to make one reference of them")
    bgr = cv2.imread(str(image), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputFileError(image, "not an image OpenCV can read")
    rgb = bgr[..., ::-1]
    h, w = rgb.shape[:2]
    camera = intrinsics if isinstance(intrinsics, PinholeCamera) else parse_intrinsics(intrinsics, w, h)
    if (camera.width, camera.height) != (w, h):
        raise LaserlineError(f"{image}: {w}x{h}, the intrinsics are for {camera.width}x{camera.height}")
    scans, gravity_cam = read_scan_files(paths)
    net, meta = load_checkpoint(checkpoint, device)
    in_size = input_size(meta, Size(w, h))
    spec = checkpoint_reference_spec(meta)
    try:
        if combine_lasers:
            reference = input_combined_reference(spec, scans, gravity_cam, camera, in_size)
        else:
            reference = input_reference(spec, scans[0], gravity_cam, camera, in_size)
    except NoReturnsError as exc:
        raise _scan_error(paths, f"no reference can be made: {exc}") from exc
    except ValueError as exc:  # two scans in one plane
        raise _scan_error(paths, f"cannot combine these scans: {exc}") from exc
    rgb_in = resize_image(rgb, in_size) if in_size != Size(w, h) else rgb
    with torch.no_grad():
        depth = predict_depth(net, to_tensors(rgb_in, reference), (h, w), refine, device)
    out = Path(out)
    if out.suffix.lower() != ".png":
        make_output_dir(out)
        out = out / f"{Path(image).stem}_depth.png"
    elif not out.parent.is_dir():
        raise LaserlineError(f"--out {out}: its folder {out.parent} does not exist")
    return write_depth_png(out, depth)
