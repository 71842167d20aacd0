"""What ``laserline inspect BAG`` (and ``prep-bag --list``) prints: the topics, the TF tree, each
laser's geometry and timing with its TF chains to the camera frames and base_footprint, and the
topics prep-bag would take without being told. A bag whose TF cannot be used is listed all the same."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...errors import InputFileError, LaserlineError
from ...geometry.transforms import TransformError, TransformTree
from .files import bag_files, bag_path, open_bag, read_errors, refusal, storage_name
from .messages import LaserInfo, header_of_raw, laser_info
from .options import IMAGE_TYPES, IMU_TYPE, INFO_TYPE, SCAN_TYPE, STATIC_TRANSFORM_HELP
from .tf import read_tree
from .topics import topic_choices

__all__ = ["TopicSummary", "LaserSummary", "BagSummary", "summarize_bag"]


@dataclass(frozen=True)
class TopicSummary:
    topic: str
    msgtype: str
    count: int
    rate_hz: float


@dataclass(frozen=True)
class LaserSummary:
    """A LaserScan topic as ``inspect`` shows it: its geometry and timing (LaserInfo of its first
    message), its rate by header stamps, and its TF chains to the camera frames and base_footprint."""

    topic: str
    info: LaserInfo
    count: int
    rate_hz: float
    first_stamp_s: float
    last_stamp_s: float
    chains: tuple[str, ...]

    def lines(self) -> list[str]:
        rate = f"{self.rate_hz:.2f} Hz by its header stamps" if self.count > 1 else "one message"
        return [
            f"laser {self.topic} (frame {self.info.frame_id!r}): {self.count} scans, {rate}, stamped "
            f"{self.first_stamp_s:.3f} .. {self.last_stamp_s:.3f} s",
            f"  {self.info.line()}",
            *(f"  {c}" for c in self.chains),
        ]


@dataclass(frozen=True)
class BagSummary:
    """What ``laserline inspect BAG`` prints: topics, TF frames, each laser and the TF chains a
    user needs, and the topics prep-bag would take without being told."""

    path: Path
    storage: str
    duration_s: float
    topics: list[TopicSummary]
    tf_frames: list[str]
    tf_edges: list[tuple[str, str, bool]]  # (parent, child, static)
    chains: list[str]  # from each laser to each camera topic's frame
    lasers: tuple[LaserSummary, ...] = ()
    cameras: tuple[str, ...] = ()  # "topic (frame)" of each image topic
    choices: tuple[str, ...] = ()
    tf_problem: str = ""  # why its TF could not be read (the bag is listed all the same)

    def lines(self) -> list[str]:
        out = [f"{self.path}: {self.storage}, {self.duration_s:.2f} s, {sum(t.count for t in self.topics)} messages"]
        w = max((len(t.topic) for t in self.topics), default=5)
        out.append("topics (type, messages, mean rate over the bag):")
        for t in self.topics:
            rate = f"{t.rate_hz:7.2f} Hz" if t.count > 1 else "      -   "
            out.append(f"  {t.topic:<{w}}  {t.msgtype:<32} {t.count:>7}  {rate}")
        if self.tf_problem:
            out.append(f"TF: cannot be used: {self.tf_problem}")
        elif self.tf_frames:
            out.append(f"TF frames ({len(self.tf_frames)}): " + ", ".join(self.tf_frames))
        else:
            out.append(
                f"TF: none (no /tf or /tf_static); prep-bag needs the laser's and the camera's frames joined: "
                f"give them with {STATIC_TRANSFORM_HELP}"
            )
        for p, c, s in self.tf_edges:
            out.append(f"  {p} -> {c} ({'static' if s else 'time-varying'})")
        for laser in self.lasers:
            out.extend(laser.lines())
        if self.cameras:
            out.append("cameras: " + ", ".join(self.cameras))
        out.extend(self.chains)
        out.extend(self.choices)
        return out


def _chain_line(tree: TransformTree, source: str, target: str, what: str) -> str:
    try:
        return f"TF chain to {what}: {' -> '.join(tree.chain(target, source))}"
    except TransformError as exc:
        return f"TF chain to {what}: none ({exc})"


def summarize_bag(path: str | os.PathLike) -> BagSummary:
    """Topics (type, count, rate by log time), the TF tree, each LaserScan topic (beams, angles,
    ranges, timing, frame, TF chains to each camera frame and base_footprint), the image topics'
    frames and the chain from each laser to each; InputFileError where rosbags cannot read it."""
    path = bag_path(path)
    reader = open_bag(path)
    try:
        dur = max(reader.duration / 1e9, 1e-9)
        topics = [
            TopicSummary(t, i.msgtype or "?", i.msgcount, (i.msgcount - 1) / dur if i.msgcount > 1 else 0.0)
            for t, i in sorted(reader.topics.items())
        ]
        try:
            tree = read_tree(reader, path)
            tf_problem = ""
        except InputFileError as exc:  # listed all the same, with what is wrong with its TF
            tree, tf_problem = TransformTree(), exc.problem
        frames_of: dict[str, str] = {}
        for t in topics:
            if t.msgtype in (SCAN_TYPE, *IMAGE_TYPES, IMU_TYPE, INFO_TYPE) and t.count:
                conns = [c for c in reader.connections if c.topic == t.topic]
                for _, _, raw in reader.messages(connections=conns):
                    frames_of[t.topic] = header_of_raw(raw, reader.is2)[1]
                    break
        lasers = [t for t in topics if t.msgtype == SCAN_TYPE and t.count]
        cams = [t.topic for t in topics if t.msgtype in IMAGE_TYPES and t.count]
        camera_frames = sorted({frames_of[t] for t in cams if frames_of.get(t)})
        what = "camera frame"
        if not camera_frames:  # no camera recorded: the optical frames TF knows (where a camera would be added)
            camera_frames = [f for f in tree.frames if "optical" in f]
            what = "camera frame (TF, no image topic)"
        laser_summaries = []
        for lt in lasers:
            conns = [c for c in reader.connections if c.topic == lt.topic]
            stamps, info = [], None
            for c, _, raw in reader.messages(connections=conns):
                if info is None:
                    info = laser_info(reader.deserialize(raw, c.msgtype))
                stamps.append(header_of_raw(raw, reader.is2)[0])
            s = np.sort(np.asarray(stamps, np.int64))
            rate = (len(s) - 1) / ((s[-1] - s[0]) / 1e9) if len(s) > 1 and s[-1] > s[0] else 0.0
            chains = []
            if tree.frames:
                chains = [_chain_line(tree, info.frame_id, f, f"{what} {f!r}") for f in camera_frames]
                chains.append(_chain_line(tree, info.frame_id, "base_footprint", "base_footprint (the floor, REP 105)"))
            laser_summaries.append(LaserSummary(lt.topic, info, lt.count, rate, s[0] / 1e9, s[-1] / 1e9, tuple(chains)))
        chains = []
        for lt in lasers:
            for ct in cams:
                a, b = frames_of.get(lt.topic, ""), frames_of.get(ct, "")
                try:
                    chain = " -> ".join(tree.chain(b, a))
                    chains.append(f"laser {lt.topic} ({a}) to camera {ct} ({b}): {chain}")
                except TransformError as exc:
                    chains.append(f"laser {lt.topic} ({a}) to camera {ct} ({b}): {exc}")
        return BagSummary(
            path,
            storage_name(bag_files(path)),
            reader.duration / 1e9,
            topics,
            tree.frames,
            tree.edges(),
            chains,
            tuple(laser_summaries),
            tuple(f"{t} ({frames_of.get(t, '?')})" for t in cams),
            tuple(topic_choices(reader, path)),
            tf_problem,
        )
    except LaserlineError:
        raise
    except read_errors() as exc:
        raise refusal(path, bag_files(path), exc, "cannot be read to its end") from None
    finally:
        reader.close()
