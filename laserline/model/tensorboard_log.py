"""TensorBoard event files of a training run (``laserline train --tensorboard``): the log's rows as
scalars and, every ``--image-every`` iterations, one picture of the batch.

The events are written by this module (TFRecord framing from the tensorboard package, PNGs by
OpenCV) into a file whose name the run chooses, ``M/tensorboard/events.out.tfevents.<start>.laserline``
(<start>: the iteration the run starts at, 10 digits), so the run folder's marker lists it before
it exists (outputs.OutputFolder) and a failed run removes it like its other files. A resumed run
writes its own file, starting with a SessionLog START at the first iteration it logs: TensorBoard
(and EventAccumulator) then drop what the interrupted run logged from there on, as log.jsonl does.

The tensorboard package is the [tensorboard] extra; without it ``--tensorboard`` is refused in one line.
"""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np

from ..errors import LaserlineError

__all__ = ["TensorBoardLog", "event_file_name", "panel_image", "check_tensorboard", "TENSORBOARD_DIR"]

TENSORBOARD_DIR = "tensorboard"  # beside log.jsonl in the run folder


def check_tensorboard() -> None:
    """LaserlineError in one line where the tensorboard package (the [tensorboard] extra) is missing."""
    try:
        from tensorboard.compat.proto import event_pb2  # noqa: F401
        from tensorboard.summary.writer import record_writer  # noqa: F401
    except ImportError as exc:
        raise LaserlineError(
            f"--tensorboard needs the tensorboard package ({exc}): pip install 'laserline[tensorboard]'"
        ) from None


def event_file_name(start: int) -> str:
    """The event file of a run that starts at iteration ``start`` (relative to the run folder)."""
    return f"{TENSORBOARD_DIR}/events.out.tfevents.{start:010d}.laserline"


def panel_image(
    rgb: np.ndarray,
    reference_m: np.ndarray,
    prediction_m: np.ndarray,
    depth_m: np.ndarray,
    max_depth_m: float | None = None,
) -> np.ndarray:
    """One picture of a batch: a row per sample, rgb | reference | prediction | ground truth.

    rgb (B,H,W,3) uint8; reference_m, prediction_m, depth_m (B,H,W) metres (depth 0 = missing,
    drawn black). The depths share one colour scale, 0 .. ``max_depth_m`` (default: the largest
    ground-truth depth). Returns (B*H, 4*W, 3) uint8 RGB."""
    if rgb.ndim != 4 or rgb.shape[-1] != 3:
        raise ValueError(f"rgb must be (B,H,W,3), got {rgb.shape}")
    for name, a in (("reference_m", reference_m), ("prediction_m", prediction_m), ("depth_m", depth_m)):
        if a.shape != rgb.shape[:3]:
            raise ValueError(f"{name} must be {rgb.shape[:3]}, got {a.shape}")
    top = float(max_depth_m) if max_depth_m else float(max(depth_m.max(), 1e-6))

    def colour(d: np.ndarray) -> np.ndarray:
        u8 = np.clip(d / top * 255.0, 0, 255).astype(np.uint8)
        c = cv2.applyColorMap(u8, cv2.COLORMAP_TURBO)[..., ::-1]  # BGR -> RGB
        return np.where((d > 0)[..., None], c, 0).astype(np.uint8)

    rows = [
        np.concatenate([rgb[i], colour(reference_m[i]), colour(prediction_m[i]), colour(depth_m[i])], axis=1)
        for i in range(len(rgb))
    ]
    return np.ascontiguousarray(np.concatenate(rows, axis=0))


class TensorBoardLog:
    """An event file being written: ``row`` (a log row's numbers), ``image`` (an RGB picture), ``close``.

    path: the event file (its folder exists); purge_from: the first iteration this run logs when it
    continues an earlier run (events of that run from there on are superseded), None for a new run."""

    def __init__(self, path: str | Path, purge_from: int | None = None) -> None:
        check_tensorboard()
        from tensorboard.compat.proto.event_pb2 import Event, SessionLog
        from tensorboard.compat.proto.summary_pb2 import Summary
        from tensorboard.summary.writer.record_writer import RecordWriter

        self._Event, self._Summary = Event, Summary
        self.path = Path(path)
        try:
            self._writer = RecordWriter(open(self.path, "wb"))
        except OSError as exc:
            raise LaserlineError(f"{self.path}: cannot write the TensorBoard events: {exc.strerror or exc}") from None
        self._write(Event(wall_time=time.time(), file_version="brain.Event:2"))
        if purge_from is not None:
            self._write(Event(wall_time=time.time(), step=purge_from, session_log=SessionLog(status=SessionLog.START)))
        self._writer.flush()

    def _write(self, event) -> None:
        self._writer.write(event.SerializeToString())

    def row(self, row: dict) -> None:
        """A log.jsonl row as scalars at step ``row["iteration"]``: ``val_x`` as ``val/x``, every
        other number (loss, ce, l1, rms, lr) as ``train/<name>``; ``iteration`` and ``seconds`` left out."""
        step = int(row["iteration"])
        values = [
            self._Summary.Value(tag=(f"val/{k[4:]}" if k.startswith("val_") else f"train/{k}"), simple_value=float(v))
            for k, v in row.items()
            if k not in ("iteration", "seconds") and isinstance(v, (int, float))
        ]
        self._write(self._Event(wall_time=time.time(), step=step, summary=self._Summary(value=values)))
        self._writer.flush()

    def image(self, tag: str, step: int, image: np.ndarray) -> None:
        """An RGB picture (H,W,3) uint8 at ``step``, PNG-encoded."""
        ok, png = cv2.imencode(".png", np.ascontiguousarray(image[..., ::-1]))
        if not ok:
            raise LaserlineError(f"{self.path}: cannot encode the picture for {tag}")
        h, w = image.shape[:2]
        img = self._Summary.Image(height=h, width=w, colorspace=3, encoded_image_string=png.tobytes())
        self._write(
            self._Event(
                wall_time=time.time(),
                step=int(step),
                summary=self._Summary(value=[self._Summary.Value(tag=tag, image=img)]),
            )
        )
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()
