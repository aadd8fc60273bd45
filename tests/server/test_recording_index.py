"""The recordings list's count of each recording's segments and bytes: right, and without a stat of every file."""

import os
import time
from pathlib import Path

import pytest

from server import recording_index
from server.loop.recorder import segment_files
from server.recording_index import recording_segments


def segment(folder: Path, k: int, size: int = 100) -> None:
    """Segment ``k`` as the recorder leaves it: written under a hidden name, then renamed."""
    partial = folder / "segments" / f".{k:06d}.parquet.partial"
    partial.write_bytes(b"x" * size)
    partial.rename(folder / "segments" / f"{k:06d}.parquet")


@pytest.fixture
def recording(tmp_path):
    folder = tmp_path / "20261218-030000"
    (folder / "segments").mkdir(parents=True)
    (folder / "meta.json").write_text("{}")
    for k in range(300):
        segment(folder, k, 100 + k)
    (folder / "segments" / ".000300.parquet.partial").write_bytes(b"x" * 5000)  # being written
    return folder


def settle(folder: Path) -> None:
    """The segments folder as it is a minute after its last change."""
    old = time.time() - 60
    os.utime(folder / "segments", (old, old))


@pytest.fixture
def stats(monkeypatch):
    """The paths ``Path.stat`` was asked for."""
    asked = []
    stat = Path.stat

    def counted(path, **kwargs):
        asked.append(path)
        return stat(path, **kwargs)

    monkeypatch.setattr(Path, "stat", counted)
    return asked


def test_it_counts_what_the_recorder_finished_as_a_walk_of_the_files_does(recording):
    segments = recording_segments(recording)
    files = segment_files(recording)
    assert segments.count == len(files) == 300 and (segments.first, segments.last) == (files[0], files[-1])
    assert segments.bytes == sum(p.stat().st_size for p in files) == sum(100 + k for k in range(300))
    assert recording_segments(recording.parent / "nothing-here") == recording_index.Segments(0, None, None, 0)


def test_a_new_segment_is_counted_at_the_next_listing_and_only_it_is_stated(recording, stats):
    recording_segments(recording)
    for k in range(300, 303):
        segment(recording, k, 7)
    stats.clear()
    segments = recording_segments(recording)
    assert segments.count == 303 and segments.last.name == "000302.parquet"
    assert segments.bytes == sum(100 + k for k in range(300)) + 3 * 7
    assert sorted(p.name for p in stats if p.suffix == ".parquet") == [f"{k:06d}.parquet" for k in range(300, 303)]


def test_a_settled_recording_is_not_listed_again(recording, stats, monkeypatch):
    settle(recording)
    first = recording_segments(recording)
    listed = []
    scandir = os.scandir
    monkeypatch.setattr(os, "scandir", lambda path: listed.append(path) or scandir(path))
    stats.clear()
    assert recording_segments(recording) == first and listed == []
    assert [p.name for p in stats] == ["segments"]  # its mtime, nothing else


def test_a_segment_renamed_in_the_same_clock_tick_as_the_listing_is_still_found(recording):
    # The mtime moves in clock ticks: a segment renamed just after a listing, within its tick, leaves the mtime
    # as the listing saw it. A recent listing is not trusted for that reason.
    before = (recording / "segments").stat().st_mtime_ns
    recording_segments(recording)
    segment(recording, 300, 9)
    os.utime(recording / "segments", ns=(before, before))
    assert recording_segments(recording).count == 301


def test_a_segment_removed_by_hand_leaves_the_count_and_the_bytes(recording):
    settle(recording)
    recording_segments(recording)
    (recording / "segments" / "000010.parquet").unlink()
    segments = recording_segments(recording)
    assert segments.count == 299 and segments.bytes == sum(100 + k for k in range(300)) - 110
