"""A stretch of a recording as frames at the stream's rate, for replay: read from the Parquet segments it spans.

A recording holds every step (docs/recording.md); a replay wants what the
live stream sends, one frame per 10 ms: the membrane potentials at the
frame's last step, every spike since the previous frame, the extensions,
efforts and body position. Only the segments that overlap the stretch are
opened (found by bisection over their footers' ``t_ms`` statistics), and
each is reduced to frames as it is read, so memory follows the answer, not
the recording.
"""

from __future__ import annotations

import bisect
import io
import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from hardware.robot import N_ACTUATORS
from server.loop.recorder import segment_files

#: The longest stretch one request may ask for (s of model time): about 3.5 MB of frames at 10 ms.
MAX_SPAN_S = 300.0
#: Frame spacing the replay may ask for (ms): the stream's 10 ms by default.
FRAME_MS_DEFAULT = 10.0
FRAME_MS_MAX = 1000.0


class ReplayError(ValueError):
    """The request cannot be answered as asked (its span or frame spacing); the text says why."""


class RecordingUnreadable(ReplayError):
    """The recording itself cannot be replayed (its meta.json, or every segment, unreadable)."""


@dataclass
class Frames:
    """Frames of one stretch: ``t_ms`` (model time at the frame's last step), ``v_mV`` (frames, cells) there,
    ``spiked`` (frames, cells) any spike since the previous frame, ``z`` and ``effort`` (frames, 4), ``x_cm``
    (frames; NaN on the real robot)."""

    labels: list[str]
    start_ms: float  # the recording's first step
    t_ms: np.ndarray
    v_mV: np.ndarray
    spiked: np.ndarray
    z: np.ndarray
    effort: np.ndarray
    x_cm: np.ndarray
    skipped_segments: int = 0

    def to_npz(self) -> bytes:
        """The frames as an ``.npz`` archive (``numpy.load``, no pickles)."""
        out = io.BytesIO()
        np.savez(
            out,
            labels=np.array(self.labels, dtype=str),
            start_ms=np.float64(self.start_ms),
            t_ms=self.t_ms,
            v_mV=self.v_mV,
            spiked=self.spiked,
            z=self.z,
            effort=self.effort,
            x_cm=self.x_cm,
            skipped_segments=np.int64(self.skipped_segments),
        )
        return out.getvalue()


@lru_cache(maxsize=16_384)
def _t_range_ms(path: str, size: int, mtime_ns: int) -> tuple[float, float]:
    """(first, last) ``t_ms`` of a segment from its footer; a finished segment never changes (size and mtime in
    the key all the same)."""
    import pyarrow.parquet as pq

    meta = pq.read_metadata(path)
    column = meta.schema.names.index("t_ms")
    stats = [meta.row_group(k).column(column).statistics for k in range(meta.num_row_groups)]
    return min(s.min for s in stats), max(s.max for s in stats)


def segment_t_range_ms(path: Path) -> tuple[float, float]:
    """(first, last) model time (ms) of a segment, from its footer."""
    stat = path.stat()
    return _t_range_ms(str(path), stat.st_size, stat.st_mtime_ns)


class _Timeline:
    """The segments' model-time ranges, read from their footers only as a bisection asks for them (a recording
    of an hour has 7 200 segments). A damaged segment takes the range of the next readable one, so that the
    bisection still sees times that never fall; reading it is then skipped."""

    def __init__(self, paths: list[Path]) -> None:
        self.paths = paths
        self._ranges: dict[int, tuple[float, float] | None] = {}

    def __len__(self) -> int:
        return len(self.paths)

    def _range(self, i: int) -> tuple[float, float] | None:
        if i not in self._ranges:
            try:
                self._ranges[i] = segment_t_range_ms(self.paths[i])
            except Exception:  # noqa: BLE001  (a torn or damaged footer fails in any of pyarrow's ways)
                self._ranges[i] = None
        return self._ranges[i]

    def first_readable(self) -> int | None:
        return next((i for i in range(len(self)) if self._range(i) is not None), None)

    def key(self, i: int) -> tuple[float, float]:
        for j in range(i, len(self)):
            if (found := self._range(j)) is not None:
                return found
        return (np.inf, np.inf)  # damaged to the end: after every time


def read_frames(folder: Path, from_s: float, to_s: float, frame_ms: float = FRAME_MS_DEFAULT) -> Frames:
    """The frames from ``from_s`` to ``to_s`` (s after the recording's first step), one per ``frame_ms``.

    Raises ReplayError for a span that is empty or too long or a frame spacing out of range, and
    RecordingUnreadable for a recording without a readable meta.json or segment.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not (np.isfinite(from_s) and np.isfinite(to_s)) or from_s < 0 or to_s <= from_s:
        raise ReplayError(f"from_s={from_s:g} and to_s={to_s:g}: need 0 <= from_s < to_s")
    if to_s - from_s > MAX_SPAN_S:
        raise ReplayError(f"{to_s - from_s:g} s asked for; at most {MAX_SPAN_S:g} s a request")
    try:
        meta = json.loads((folder / "meta.json").read_text())
        labels, dt_ms = list(meta["labels"]), float(meta["dt_ms"])
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise RecordingUnreadable(f"the recording's meta.json is unreadable ({type(error).__name__})") from None
    if not dt_ms <= frame_ms <= FRAME_MS_MAX:
        raise ReplayError(f"frame_ms={frame_ms:g}: between the recording's dt ({dt_ms:g} ms) and {FRAME_MS_MAX:g}")
    timeline = _Timeline(segment_files(folder))
    if timeline.first_readable() is None:
        raise RecordingUnreadable("the recording has no readable segment")
    start_ms = (
        timeline.key(timeline.first_readable())[0] - dt_ms
    )  # t_ms ends a step: the recording began a step earlier
    lo_ms, hi_ms = start_ms + from_s * 1000.0, start_ms + to_s * 1000.0
    indices = range(len(timeline))
    first = bisect.bisect_left(indices, lo_ms, key=lambda i: timeline.key(i)[1])
    last = bisect.bisect_right(indices, hi_ms, key=lambda i: timeline.key(i)[0])
    skipped = 0
    v_columns = [f"v:{label}" for label in labels]
    spike_columns = [f"spike:{label}" for label in labels]
    z_columns = [f"z{a}" for a in range(1, N_ACTUATORS + 1)]
    effort_columns = [f"effort{a}" for a in range(1, N_ACTUATORS + 1)]
    wanted = ["t_ms", *v_columns, *spike_columns, *z_columns, *effort_columns, "x_cm"]
    parts: list[tuple] = []
    for path in timeline.paths[first:last]:
        try:
            table = pq.ParquetFile(path).read(columns=wanted)  # a plain file: no dataset discovery
        except (OSError, ValueError, pa.ArrowException):
            skipped += 1
            continue
        t_ms = table.column("t_ms").to_numpy()
        inside = (t_ms > lo_ms) & (t_ms <= hi_ms)
        if not inside.any():
            continue

        def matrix(names: list[str], dtype, rows: np.ndarray = inside, table=table) -> np.ndarray:
            return np.column_stack([table.column(n).to_numpy(zero_copy_only=False)[rows] for n in names]).astype(dtype)

        spikes = matrix(spike_columns, bool)
        t_in = t_ms[inside]
        # Frame k holds the steps that end in (k, k + 1] frame_ms, as a live frame holds the steps up to its t_ms.
        bins = np.ceil((t_in - start_ms) / frame_ms - 1e-9).astype(np.int64) - 1
        starts = np.flatnonzero(np.diff(bins, prepend=bins[0] - 1) != 0)
        spiked = np.logical_or.reduceat(spikes, starts, axis=0)
        ends = np.append(starts[1:], len(t_in)) - 1
        part = (
            bins[ends],
            t_in[ends],
            matrix(v_columns, np.float32)[ends],
            spiked,
            matrix(z_columns, np.float32)[ends],
            matrix(effort_columns, np.float32)[ends],
            table.column("x_cm").to_numpy()[inside][ends].astype(np.float32),
        )
        if parts and parts[-1][0][-1] == part[0][0]:  # a frame split between two segments: one frame
            previous = parts[-1]
            merged_spikes = previous[3][-1] | part[3][0]
            parts[-1] = tuple(column[:-1] for column in previous)
            part[3][0] = merged_spikes
        parts.append(part)
    n_cells = len(labels)
    if parts:
        columns = [np.concatenate([p[k] for p in parts]) for k in range(7)]
    else:
        empty = np.zeros(0)
        columns = [empty, empty, np.zeros((0, n_cells), np.float32), np.zeros((0, n_cells), bool)]
        columns += [np.zeros((0, N_ACTUATORS), np.float32)] * 2 + [np.zeros(0, np.float32)]
    _, t, v, spiked, z, effort, x_cm = columns
    return Frames(labels, start_ms, t.astype(np.float64), v, spiked, z, effort, x_cm, skipped)
