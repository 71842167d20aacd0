"""PNG previews of a record sample: the scan line on the image, depths, difference, top view."""

from __future__ import annotations

import json

import cv2
import numpy as np

from ..geometry.camera import PinholeCamera
from ..geometry.gravity import R_level_cam_from_gravity

__all__ = ["colorize_depth", "colorize_difference", "draw_scan_on_image", "scan_top_view", "sample_preview"]


def colorize_depth(depth_m: np.ndarray, max_depth_m: float) -> np.ndarray:
    """(H, W) metres -> (H, W, 3) uint8 RGB (turbo colour map), missing (0) black."""
    d = np.clip(np.asarray(depth_m, float) / max(max_depth_m, 1e-6), 0, 1)
    rgb = cv2.applyColorMap((d * 255).astype(np.uint8), cv2.COLORMAP_TURBO)[..., ::-1]
    return np.where((np.asarray(depth_m) > 0)[..., None], rgb, 0).astype(np.uint8)


def colorize_difference(a_m: np.ndarray, b_m: np.ndarray, limit_m: float = 1.0) -> np.ndarray:
    """a - b as blue (negative) .. white .. red (positive), clipped at +-limit_m; black where a is 0."""
    diff = np.clip((np.asarray(a_m, float) - b_m) / limit_m, -1, 1)
    r = np.where(diff > 0, 1.0, 1.0 + diff)
    b = np.where(diff < 0, 1.0, 1.0 - diff)
    g = 1.0 - np.abs(diff)
    rgb = (np.stack([r, g, b], axis=-1) * 255).astype(np.uint8)
    return np.where((np.asarray(a_m) > 0)[..., None], rgb, 0).astype(np.uint8)


def _scan_points_level(angles: np.ndarray, ranges: np.ndarray, origin: np.ndarray) -> np.ndarray:
    return np.stack(
        [origin[0] + ranges * np.cos(angles), origin[1] + ranges * np.sin(angles), np.full_like(ranges, origin[2])], -1
    )


def draw_scan_on_image(
    rgb: np.ndarray,
    camera: PinholeCamera,
    gravity_cam: np.ndarray,
    angles: np.ndarray,
    ranges: np.ndarray,
    ranges_filtered: np.ndarray,
    origin_level: np.ndarray,
) -> np.ndarray:
    """The image with the filtered scan (yellow line) and raw returns (red dots) projected onto it:
    where the laser plane meets the scene."""
    img = np.ascontiguousarray(rgb.copy())
    R = R_level_cam_from_gravity(gravity_cam)
    for rr, colour, as_line in ((ranges_filtered, (255, 220, 0), True), (ranges, (255, 0, 0), False)):
        p_cam = _scan_points_level(angles, rr, origin_level) @ R  # level -> camera: R^T p
        uv, z = camera.project(p_cam)
        ok = np.isfinite(uv).all(axis=1) & (z > 0.05)
        pts = np.round(uv[ok]).astype(np.int32)
        if as_line and len(pts) > 1:
            cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, colour, 2, cv2.LINE_AA)
        else:
            for u, v in pts:
                if 0 <= u < img.shape[1] and 0 <= v < img.shape[0]:
                    cv2.circle(img, (int(u), int(v)), 2, colour, -1)
    return img


def scan_top_view(
    angles: np.ndarray,
    ranges: np.ndarray,
    ranges_filtered: np.ndarray,
    origin_level: np.ndarray,
    camera: PinholeCamera | None = None,
    size_px: int = 480,
    extent_m: float = 6.0,
) -> np.ndarray:
    """Bird's-eye view (+x up the image, +y to the left): laser at the bottom centre, returns in
    red, the filtered polyline in yellow, the camera's horizontal field of view in grey."""
    img = np.full((size_px, size_px, 3), 30, np.uint8)
    scale = (size_px - 20) / extent_m
    cx, cy = size_px // 2, size_px - 10

    def to_px(x, y):
        return np.stack([cx - y * scale, cy - x * scale], -1)

    step = 1 if extent_m <= 10 else 10  # range rings every metre indoors, every 10 m outdoors
    for r in range(step, int(extent_m) + 1, step):
        cv2.circle(img, (cx, cy), int(r * scale), (60, 60, 60), 1)
    if camera is not None:
        half = np.arctan2(camera.width / 2, camera.fx)
        for a in (-half, half):
            e = to_px(extent_m * np.cos(a), extent_m * np.sin(a))
            cv2.line(img, (cx, cy), (int(e[0]), int(e[1])), (110, 110, 110), 1)
    o = np.asarray(origin_level, float)
    pf = to_px(o[0] + ranges_filtered * np.cos(angles), o[1] + ranges_filtered * np.sin(angles))
    ok = np.isfinite(pf).all(axis=1)
    cv2.polylines(img, [np.round(pf[ok]).astype(np.int32).reshape(-1, 1, 2)], False, (255, 220, 0), 1, cv2.LINE_AA)
    pr = to_px(o[0] + ranges * np.cos(angles), o[1] + ranges * np.sin(angles))
    for u, v in np.round(pr[np.isfinite(pr).all(axis=1)]).astype(int):
        if 0 <= u < size_px and 0 <= v < size_px:
            img[v, u] = (255, 40, 40)
    cv2.circle(img, (cx, cy), 4, (0, 255, 0), -1)
    return img


def _label(img: np.ndarray, text: str) -> np.ndarray:
    img = np.ascontiguousarray(img.copy())
    cv2.putText(img, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)  # outline
    cv2.putText(img, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def sample_preview(sample: dict, max_depth_m: float = 10.0) -> np.ndarray:
    """One (2H, 3W, 3) RGB panel: image + scan | ground truth | reference / difference | top view | info."""
    rgb = sample["rgb"]
    h, w = rgb.shape[:2]
    camera = PinholeCamera.from_matrix(sample["intrinsics"], w, h)
    angles = sample["scan_angles"].astype(float)
    ranges = sample["scan_ranges"].astype(float)
    filt = sample["scan_ranges_filtered"].astype(float)
    origin = sample["laser_origin_level"].astype(float)
    depth, ref = sample["depth"], sample["reference"]
    finite = filt[np.isfinite(filt)]
    extent = float(np.clip(1.1 * np.percentile(finite, 90), 6.0, 80.0)) if finite.size else 6.0
    side = min(w, h)  # a square view, centred in the panel
    square = scan_top_view(angles, ranges, filt, origin, camera, size_px=side, extent_m=extent)
    top = np.full((h, w, 3), 30, np.uint8)
    y0, x0 = (h - side) // 2, (w - side) // 2
    top[y0 : y0 + side, x0 : x0 + side] = square
    info = np.full((h, w, 3), 20, np.uint8)
    lines = [
        f"frame {sample.get('frame_id', '?')}  scene {sample.get('scene', '')}",
        f"laser {float(sample['laser_height_m']):.2f} m above floor",
        f"camera {float(sample['camera_height_m']):.3f} m above floor",
        "gravity_cam " + " ".join(f"{g:+.3f}" for g in sample["gravity_cam"]),
        f"returns {int(np.isfinite(ranges).sum())}/{len(ranges)} beams",
    ]
    valid = depth > 0
    if valid.any():
        err = np.abs(depth - ref)[valid]
        lines.append(f"|gt - ref| median {np.median(err):.3f} m over {int(valid.sum())} px")
    try:
        q = json.loads(sample.get("quality", "{}"))
    except (TypeError, ValueError):
        q = {}
    lines.append(", ".join(f"{k} {v}" for k, v in sorted(q.items()) if k not in ("flags", "gupta_gravity_cam")))
    if q.get("flags"):
        lines.append("flags: " + ", ".join(q["flags"]))
    for k, t in enumerate(lines):
        cv2.putText(info, t[:90], (8, 26 + 22 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (230, 230, 230), 1, cv2.LINE_AA)
    row1 = [
        _label(
            draw_scan_on_image(rgb, camera, sample["gravity_cam"], angles, ranges, filt, origin), "image + laser plane"
        ),
        _label(colorize_depth(depth, max_depth_m), "ground truth depth"),
        _label(colorize_depth(ref, max_depth_m), "reference depth"),
    ]
    row2 = [
        _label(colorize_difference(depth, ref), "gt - reference (+-1 m)"),
        _label(top, "top view of the scan"),
        info,
    ]
    return np.concatenate([np.concatenate(row1, 1), np.concatenate(row2, 1)], 0)
