"""Synthetic indoor rooms with exact ground truth (the scene side; the files are written by
synth/nyu.py and synth/nyu_raw.py).

World frame: z up, floor at z = 0. A room is floor, four walls and a ceiling, with furniture
boxes, tables, shelves and clutter that is not axis-aligned. A scene is a list of primitives
(plain JSON-able dicts) so it can be rebuilt later to cast the true laser at any height.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from ..geometry.camera import NYU_COLOR_CAMERA, PinholeCamera
from ..geometry.gravity import R_level_cam_from_gravity
from ..geometry.scan import SensorModel, beam_angles
from .raycast import MeshScene

__all__ = ["RoomView", "make_room", "scale_room", "place_camera", "render_view", "true_laser_ranges", "build_meshes"]

SCENE_TYPES = ("bedroom", "kitchen", "living_room", "office", "bathroom", "study")


def _rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def _rot_zc(a: float) -> np.ndarray:  # about the camera's optical (z) axis
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _T(R: np.ndarray, t) -> list[list[float]]:
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = t
    return M.round(9).tolist()


def _box(extents, R, centre, color, pattern) -> dict:
    return {
        "kind": "box",
        "extents": [float(e) for e in extents],
        "transform": _T(R, centre),
        "color": [float(c) for c in color],
        "pattern": int(pattern),
    }


def make_room(rng: np.random.Generator) -> dict:
    """A random room: {"size": [x, y, z], "primitives": [...], "footprints": [[x0, y0, x1, y1], ...]}."""
    room = _RoomBuilder(rng)
    room.shell()
    for _ in range(rng.integers(1, 4)):  # cabinets, beds, sofas
        room.box()
    for _ in range(rng.integers(0, 3)):  # tables: a top on four legs
        room.table()
    for _ in range(rng.integers(0, 2)):  # shelves: a frame with boards
        room.shelf()
    for _ in range(rng.integers(2, 7)):  # floor clutter, not axis-aligned
        room.clutter()
    return {"size": [room.W, room.D, room.H], "primitives": room.prims, "footprints": room.feet}


class _RoomBuilder:
    """make_room's steps, each drawing from ``rng`` in turn (the order of the draws is the room)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.W, self.D, self.H = rng.uniform(3.0, 6.5), rng.uniform(3.0, 6.0), rng.uniform(2.4, 3.1)
        self.prims: list[dict] = []
        self.feet: list[list[float]] = []

    def shell(self) -> None:
        """Floor, ceiling and four walls, 0.1 m thick."""
        W, D, H, rng, t = self.W, self.D, self.H, self.rng, 0.1
        wall_color = rng.uniform(0.5, 0.95, 3)
        self.prims.append(
            _box([W + 2 * t, D + 2 * t, t], np.eye(3), [W / 2, D / 2, -t / 2], rng.uniform(0.2, 0.7, 3), 1)
        )
        self.prims.append(
            _box([W + 2 * t, D + 2 * t, t], np.eye(3), [W / 2, D / 2, H + t / 2], rng.uniform(0.8, 1.0, 3), 0)
        )
        self.prims.append(_box([t, D + 2 * t, H], np.eye(3), [-t / 2, D / 2, H / 2], wall_color, 2))
        self.prims.append(_box([t, D + 2 * t, H], np.eye(3), [W + t / 2, D / 2, H / 2], wall_color * 0.95, 2))
        self.prims.append(_box([W, t, H], np.eye(3), [W / 2, -t / 2, H / 2], wall_color * 0.9, 2))
        self.prims.append(_box([W, t, H], np.eye(3), [W / 2, D + t / 2, H / 2], wall_color * 0.85, 2))

    def free_spot(self, sx: float, sy: float, against_wall: bool) -> tuple[float, float, float] | None:
        """(x, y, yaw) of a footprint sx x sy that overlaps no other (30 tries), recorded; None if none."""
        W, D, rng = self.W, self.D, self.rng
        for _ in range(30):
            yaw = float(rng.choice([0.0, np.pi / 2])) if against_wall else float(rng.uniform(0, np.pi))
            ex = abs(np.cos(yaw)) * sx + abs(np.sin(yaw)) * sy
            ey = abs(np.sin(yaw)) * sx + abs(np.cos(yaw)) * sy
            if ex > W - 0.2 or ey > D - 0.2:
                continue
            if against_wall:
                side = rng.integers(4)
                x = [
                    ex / 2 + 0.01,
                    W - ex / 2 - 0.01,
                    rng.uniform(ex / 2, W - ex / 2),
                    rng.uniform(ex / 2, W - ex / 2),
                ][side]
                y = [
                    rng.uniform(ey / 2, D - ey / 2),
                    rng.uniform(ey / 2, D - ey / 2),
                    ey / 2 + 0.01,
                    D - ey / 2 - 0.01,
                ][side]
            else:
                x, y = rng.uniform(ex / 2 + 0.3, W - ex / 2 - 0.3), rng.uniform(ey / 2 + 0.3, D - ey / 2 - 0.3)
            fp = [x - ex / 2, y - ey / 2, x + ex / 2, y + ey / 2]
            if all(fp[2] < f[0] or fp[0] > f[2] or fp[3] < f[1] or fp[1] > f[3] for f in self.feet):
                self.feet.append(fp)
                return x, y, yaw
        return None

    def box(self) -> None:
        """A cabinet, bed or sofa: a solid box, mostly against a wall."""
        rng = self.rng
        sx, sy, sz = rng.uniform(0.4, 2.0), rng.uniform(0.4, 1.6), rng.uniform(0.3, 1.2)
        spot = self.free_spot(sx, sy, bool(rng.random() < 0.7))
        if spot:
            x, y, yaw = spot
            self.prims.append(_box([sx, sy, sz], _rot_z(yaw), [x, y, sz / 2], rng.uniform(0.1, 0.9, 3), 3))

    def table(self) -> None:
        """A top on four legs, with tilted clutter on it."""
        rng = self.rng
        sx, sy, top = rng.uniform(0.7, 1.6), rng.uniform(0.5, 1.0), rng.uniform(0.68, 0.78)
        spot = self.free_spot(sx, sy, bool(rng.random() < 0.3))
        if not spot:
            return
        x, y, yaw = spot
        R = _rot_z(yaw)
        col = rng.uniform(0.2, 0.8, 3)
        self.prims.append(_box([sx, sy, 0.04], R, [x, y, top - 0.02], col, 3))
        for lx in (-1, 1):
            for ly in (-1, 1):
                c = np.array([x, y, 0]) + R @ np.array([lx * (sx / 2 - 0.05), ly * (sy / 2 - 0.05), 0])
                self.prims.append(_box([0.05, 0.05, top - 0.04], R, [c[0], c[1], (top - 0.04) / 2], col * 0.8, 0))
        for _ in range(rng.integers(0, 3)):  # clutter on the table, tilted
            e = rng.uniform(0.08, 0.3, 3)
            Rc = _rot_z(rng.uniform(0, 2 * np.pi)) @ _rot_x(rng.uniform(-0.3, 0.3)) @ _rot_y(rng.uniform(-0.3, 0.3))
            off = R @ np.array([rng.uniform(-sx / 3, sx / 3), rng.uniform(-sy / 3, sy / 3), 0])
            self.prims.append(_box(e, Rc, [x + off[0], y + off[1], top + e.max() / 2], rng.uniform(0, 1, 3), 4))

    def shelf(self) -> None:
        """A frame with boards every 0.4 m, against a wall."""
        rng = self.rng
        sx, sy, sz = rng.uniform(0.8, 1.5), rng.uniform(0.3, 0.45), rng.uniform(1.5, 2.1)
        spot = self.free_spot(sx, sy, True)
        if not spot:
            return
        x, y, yaw = spot
        R = _rot_z(yaw)
        col = rng.uniform(0.3, 0.9, 3)
        for side in (-1, 1):
            c = np.array([x, y, 0]) + R @ np.array([side * (sx / 2 - 0.02), 0, 0])
            self.prims.append(_box([0.04, sy, sz], R, [c[0], c[1], sz / 2], col, 3))
        c = np.array([x, y, 0]) + R @ np.array([0, sy / 2 - 0.01, 0])
        self.prims.append(_box([sx, 0.02, sz], R, [c[0], c[1], sz / 2], col * 0.7, 3))
        for k in range(1, int(sz / 0.4) + 1):
            self.prims.append(_box([sx - 0.08, sy, 0.03], R, [x, y, min(k * 0.4, sz - 0.015)], col, 3))

    def clutter(self) -> None:
        """A tilted box or cylinder resting on the floor."""
        rng = self.rng
        e = rng.uniform(0.15, 0.6, 3)
        spot = self.free_spot(e[0], e[1], False)
        if not spot:
            return
        x, y, yaw = spot
        Rc = _rot_z(yaw) @ _rot_x(rng.uniform(-0.25, 0.25)) @ _rot_y(rng.uniform(-0.25, 0.25))
        zc = 0.5 * float(np.abs(Rc[2]) @ e)  # rests on the floor
        if rng.random() < 0.3:
            self.prims.append(
                {
                    "kind": "cylinder",
                    "radius": float(e[0] / 2),
                    "height": float(e[2]),
                    "transform": _T(Rc, [x, y, zc]),
                    "color": rng.uniform(0, 1, 3).tolist(),
                    "pattern": 4,
                }
            )
        else:
            self.prims.append(_box(e, Rc, [x, y, zc], rng.uniform(0, 1, 3), 4))


def scale_room(room: dict, scale: float) -> dict:
    """The room with every length times ``scale`` and its textures stretched with it, so that a
    camera pose scaled the same sees the same image and ``scale`` times the depth: a set of
    rooms of varying scale cannot be measured from one image alone."""
    if scale <= 0:
        raise ValueError(f"scale must be positive, got {scale}")
    out = {
        **room,
        "size": [float(v) * scale for v in room["size"]],
        "scale": float(room.get("scale", 1.0)) * scale,
        "footprints": [[float(v) * scale for v in f] for f in room["footprints"]],
        "primitives": [],
    }
    for p in room["primitives"]:
        q = dict(p)
        T = np.array(p["transform"], dtype=float)
        T[:3, 3] *= scale
        q["transform"] = T.tolist()
        for key in ("extents",):
            if key in q:
                q[key] = [float(v) * scale for v in q[key]]
        for key in ("radius", "height"):
            if key in q:
                q[key] = float(q[key]) * scale
        out["primitives"].append(q)
    return out


def build_meshes(room: dict) -> list[tuple[np.ndarray, np.ndarray]]:
    """(vertices, faces) of every primitive of a room, in the order of room["primitives"]."""
    out = []
    for p in room["primitives"]:
        T = np.array(p["transform"])
        if p["kind"] == "box":
            m = trimesh.creation.box(extents=p["extents"], transform=T)
        elif p["kind"] == "cylinder":
            m = trimesh.creation.cylinder(radius=p["radius"], height=p["height"], sections=24, transform=T)
        else:
            raise ValueError(f"unknown primitive {p['kind']!r}")
        out.append((np.asarray(m.vertices), np.asarray(m.faces)))
    return out


@dataclass(frozen=True)
class RoomView:
    """One camera pose in a room: R_world_cam maps camera-frame vectors to world vectors."""

    R_world_cam: np.ndarray
    position_world: np.ndarray

    @property
    def camera_height_m(self) -> float:
        return float(self.position_world[2])

    @property
    def gravity_cam(self) -> np.ndarray:
        return self.R_world_cam.T @ np.array([0.0, 0.0, -1.0])


def place_camera(
    room: dict,
    rng: np.random.Generator,
    height_range_m: tuple[float, float] = (0.9, 1.7),
    pitch_range_deg: tuple[float, float] = (-35.0, 10.0),
    roll_max_deg: float = 10.0,
    scene: MeshScene | None = None,
    min_view_depth_m: float = 1.5,
    tries: int = 20,
) -> RoomView:
    """A camera inside the room, clear of walls and furniture footprints, at NYU-like poses.

    NYU frames film rooms, not walls at arm's length: with a ``scene`` given, poses whose
    central 5x5 rays have a median depth under ``min_view_depth_m`` are drawn again (up to
    ``tries`` times; the last pose is kept whatever it sees).
    """
    view = _draw_pose(room, rng, height_range_m, pitch_range_deg, roll_max_deg)
    if scene is None:
        return view
    u = np.linspace(-0.3, 0.3, 5)
    grid = np.stack([*np.meshgrid(u, u * 0.75), np.ones((5, 5))], axis=-1).reshape(-1, 3)
    for _ in range(tries - 1):
        t = scene.cast(view.position_world, grid @ view.R_world_cam.T)["t_hit"]
        if np.median(t) >= min_view_depth_m:
            break
        view = _draw_pose(room, rng, height_range_m, pitch_range_deg, roll_max_deg)
    return view


def _draw_pose(room, rng, height_range_m, pitch_range_deg, roll_max_deg) -> RoomView:
    W, D, _ = room["size"]
    for _ in range(200):
        x, y = rng.uniform(0.5, W - 0.5), rng.uniform(0.5, D - 0.5)
        if all(not (f[0] - 0.3 < x < f[2] + 0.3 and f[1] - 0.3 < y < f[3] + 0.3) for f in room["footprints"]):
            break
    z = rng.uniform(*height_range_m)
    yaw = rng.uniform(-np.pi, np.pi)
    pitch = np.radians(rng.uniform(*pitch_range_deg))
    roll = np.radians(rng.uniform(-roll_max_deg, roll_max_deg))
    # Level camera looking along yaw: z_cam forward, x_cam right, y_cam down.
    fwd = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    right = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    R_level0 = np.stack([right, np.cross(fwd, right), fwd], axis=1)
    # Pitch up turns forward towards -y_cam: a rotation about x_cam by +pitch; then roll.
    R = R_level0 @ _rot_x(pitch) @ _rot_zc(roll)
    return RoomView(R, np.array([x, y, z]))


def _texture(point: np.ndarray, normal: np.ndarray, pattern: np.ndarray) -> np.ndarray:
    """Procedural texture in [0.55, 1] from the world position, per primitive pattern id."""
    x, y, z = point[..., 0], point[..., 1], point[..., 2]
    # cells offset by half a cell: the floor (z = 0) and walls sit mid-cell, not on a cell
    # boundary where rounding of the hit point would flip the colour pixel by pixel
    checker = ((np.floor(x * 4 + 0.5) + np.floor(y * 4 + 0.5) + np.floor(z * 4 + 0.5)) % 2) * 0.25
    stripes = 0.125 * (1 + np.sin(25 * (x + y + z)))
    grain = 0.125 * (1 + np.sin(40 * x + 13 * np.sin(7 * y)) * np.cos(31 * z))
    tex = np.select(
        [pattern == 1, pattern == 2, pattern == 3, pattern == 4], [checker, stripes, grain, checker + grain / 2], 0.05
    )
    return 1.0 - tex


def render_view(
    room: dict,
    view: RoomView,
    camera: PinholeCamera = NYU_COLOR_CAMERA,
    scene: MeshScene | None = None,
    rays_cam: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact camera-z depth (H, W) metres (0 = no hit) and textured RGB (H, W, 3) uint8.

    rays_cam: (H, W, 3) per-pixel rays with z = 1 in place of the pinhole's (a lens with
    distortion: see geometry.registration.undistorted_rays)."""
    scene = scene or MeshScene(build_meshes(room))
    rays = camera.pixel_rays() if rays_cam is None else rays_cam
    rays_world = rays @ view.R_world_cam.T  # camera z = 1, so t_hit = depth
    hit = scene.cast(view.position_world, rays_world)
    depth = np.where(np.isfinite(hit["t_hit"]), hit["t_hit"], 0.0)
    colors = np.array([p["color"] for p in room["primitives"]] + [[0, 0, 0]])
    patterns = np.array([p["pattern"] for p in room["primitives"]] + [0])
    m = hit["mesh"]
    points = view.position_world + rays_world * depth[..., None]
    n = hit["normal"]
    light = np.array([0.3, 0.5, 0.81])
    shade = 0.55 + 0.45 * np.abs(n @ light)
    rgb = colors[m] * (shade * _texture(points / room.get("scale", 1.0), n, patterns[m]))[..., None]
    return depth, np.clip(rgb * 255 + 0.5, 0, 255).astype(np.uint8)


def true_laser_ranges(
    room: dict,
    view: RoomView,
    laser_height_m: float,
    sensor: SensorModel,
    scene: MeshScene | None = None,
) -> np.ndarray:
    """Ranges (B,) of the ideal 2D laser, NaN = no return: horizontal rays cast in the room from
    the laser's origin (on the camera's vertical axis, laser_height_m above the floor), beam
    bearings in the level frame of the camera's true gravity (see geometry.gravity)."""
    scene = scene or MeshScene(build_meshes(room))
    angle_min, inc, count = beam_angles(sensor)
    theta = angle_min + inc * np.arange(count)
    R_level_cam = R_level_cam_from_gravity(view.gravity_cam)
    R_world_level = view.R_world_cam @ R_level_cam.T
    dirs = np.stack([np.cos(theta), np.sin(theta), np.zeros_like(theta)], axis=-1) @ R_world_level.T
    origin = view.position_world.copy()
    origin[2] = laser_height_m
    t = scene.cast(origin, dirs)["t_hit"]
    r = np.where(np.isfinite(t), t, np.nan)
    with np.errstate(invalid="ignore"):
        r[(r < sensor.min_range_m) | (r > sensor.max_range_m)] = np.nan
    return r
