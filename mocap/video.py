"""Reading videos frame by frame, decoding in a background thread (OpenCV releases the GIL)."""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from mocap.config import MocapError


@dataclass(frozen=True)
class VideoInfo:
    path: Path
    frames: int
    fps: float
    width: int
    height: int

    @property
    def duration_s(self) -> float:
        return self.frames / self.fps


def probe(path: Path) -> VideoInfo:
    """Check that ``path`` is a readable video with frames; MocapError says what is wrong."""
    path = Path(path)
    if not path.exists():
        raise MocapError(f"{path}: no such file")
    if not path.is_file():
        raise MocapError(f"{path}: not a file")
    try:
        with open(path, "rb") as f:
            head = f.read(16)
    except OSError as error:
        raise MocapError(f"{path}: cannot read it ({error.strerror or error})") from error
    if not head:
        raise MocapError(f"{path}: the file is empty")
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise MocapError(f"{path}: not a video OpenCV can decode (MP4/H.264, MPEG-4, MJPEG, AVI, ...)")
        ok, frame = cap.read()
        if not ok or frame is None:
            raise MocapError(f"{path}: a video container with no decodable frame")
        fps = cap.get(cv2.CAP_PROP_FPS)
        frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    finally:
        cap.release()
    if not np.isfinite(fps) or fps <= 0 or fps > 1000:
        raise MocapError(f"{path}: the video reports {fps} frames per second; cannot tell time")
    return VideoInfo(path, max(frames, 1), float(fps), frame.shape[1], frame.shape[0])


def frames(path: Path, prefetch: int = 16) -> Iterator[np.ndarray]:
    """BGR frames of a video in order; decoding runs ahead in a thread."""
    buffer: queue.Queue = queue.Queue(maxsize=prefetch)
    stop = threading.Event()

    def decode() -> None:
        # One decoder thread: the tracker works on the other core meanwhile.
        cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG, [cv2.CAP_PROP_N_THREADS, 1])
        if not cap.isOpened():
            cap = cv2.VideoCapture(str(path))
        try:
            while not stop.is_set():
                ok, frame = cap.read()
                if not ok:
                    break
                buffer.put(frame)
        finally:
            cap.release()
            buffer.put(None)

    thread = threading.Thread(target=decode, name="mocap-decode", daemon=True)
    thread.start()
    try:
        while (frame := buffer.get()) is not None:
            yield frame
    finally:
        stop.set()
        while thread.is_alive():
            try:
                buffer.get_nowait()
            except queue.Empty:
                thread.join(timeout=0.05)
