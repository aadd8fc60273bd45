"""A stretch of a recording as frames at the stream's rate: the replay's reading of the Parquet segments."""

import numpy as np
import pyarrow.parquet as pq
import pytest

from server.loop.recorder import Recorder
from server.loop.rows import BLOCK_ROWS, RowLayout
from server.recording_frames import MAX_SPAN_S, RecordingUnreadable, ReplayError, read_frames

LABELS = ("A.E1", "A.E2")
DT_MS = 0.5
SPIKE_STEPS = {0: [5, 1999, 2000, 5997], 1: [1200, 1201]}  # cell: steps (0-based) at which it spiked


def record(folder, steps=6000, segment_s=0.3):
    """``steps`` steps of two cells: v(step) = step / 10 mV, z1 = step / steps, spikes at SPIKE_STEPS."""
    layout = RowLayout(len(LABELS))
    recorder = Recorder(folder, LABELS, DT_MS, segment_s=segment_s)
    for start in range(0, steps, BLOCK_ROWS):
        step = np.arange(start, start + BLOCK_ROWS)
        block = np.zeros((BLOCK_ROWS, layout.width))
        block[:, layout.step] = step
        block[:, layout.t_ms] = (step + 1) * DT_MS
        block[:, layout.state.start] = step / 10.0  # v of A.E1
        block[:, layout.state.start + 1] = -step / 10.0  # v of A.E2
        for cell, spikes in SPIKE_STEPS.items():
            for s in spikes:
                if start <= s < start + BLOCK_ROWS:
                    block[s - start, layout.spikes.start + cell] = 1.5
        block[:, layout.z.start] = step / steps
        block[:, layout.x_cm] = step / 1000.0
        recorder.offer(block)
    recorder.close()
    return folder


@pytest.fixture
def recording(tmp_path):
    return record(tmp_path / "rec")


def test_frames_hold_the_last_step_of_each_frame_and_every_spike_even_across_segments(recording):
    # Segments of 600 steps (300 ms) against frames of 7 ms (14 steps): frames straddle segment ends.
    frames = read_frames(recording, 0.0, 3.0, frame_ms=7.0)
    assert len(frames.t_ms) == int(np.ceil(3000 / 7)) and np.all(np.diff(frames.t_ms) > 0)
    last_step = np.round(frames.t_ms / DT_MS).astype(int) - 1
    assert np.allclose(frames.v_mV[:, 0], last_step / 10.0) and np.allclose(frames.v_mV[:, 1], -last_step / 10.0)
    assert np.allclose(frames.z[:, 0], last_step / 6000) and np.allclose(frames.x_cm, last_step / 1000.0)
    for cell, spikes in SPIKE_STEPS.items():
        frame_of = [int(np.ceil((s + 1) * DT_MS / 7.0)) - 1 for s in spikes]  # step s ends at (s + 1) dt
        assert sorted(np.flatnonzero(frames.spiked[:, cell])) == sorted(set(frame_of)), cell
    assert frames.labels == list(LABELS) and frames.start_ms == 0.0 and frames.skipped_segments == 0


def test_a_stretch_reads_only_the_segments_it_spans(recording, monkeypatch):
    opened = []
    parquet_file = pq.ParquetFile
    monkeypatch.setattr(pq, "ParquetFile", lambda path, **kw: opened.append(path) or parquet_file(path, **kw))
    frames = read_frames(recording, 1.0, 1.25)  # 10 ms frames
    assert frames.t_ms[0] == pytest.approx(1010.0) and frames.t_ms[-1] == pytest.approx(1250.0)
    assert len(frames.t_ms) == 25
    assert [p.name for p in opened] == ["000003.parquet", "000004.parquet"]  # 900-1200 and 1200-1500 ms alone


def test_bad_requests_and_damaged_recordings_say_what_is_wrong(recording, tmp_path):
    for from_s, to_s, frame_ms, words in (
        (2.0, 1.0, 10.0, "need 0 <= from_s < to_s"),
        (-1.0, 1.0, 10.0, "need 0 <= from_s < to_s"),
        (0.0, float("nan"), 10.0, "need 0 <= from_s < to_s"),
        (0.0, MAX_SPAN_S + 1, 10.0, f"at most {MAX_SPAN_S:g} s"),
        (0.0, 1.0, 0.1, "between the recording's dt (0.5 ms) and 1000"),
    ):
        with pytest.raises(ReplayError, match=words.replace("(", r"\(").replace(")", r"\)")):
            read_frames(recording, from_s, to_s, frame_ms)
    # A torn segment is skipped and counted; the rest replays.
    (recording / "segments" / "000003.parquet").write_bytes(b"PAR1 torn")
    frames = read_frames(recording, 0.0, 3.0)
    assert frames.skipped_segments == 1 and len(frames.t_ms) == 300 - 30
    empty = tmp_path / "empty"
    (empty / "segments").mkdir(parents=True)
    (empty / "meta.json").write_text((recording / "meta.json").read_text())
    with pytest.raises(RecordingUnreadable, match="no readable segment"):
        read_frames(empty, 0.0, 1.0)
