"""Recordings against a real server: listed with their size, downloaded whole, readable by pandas."""

import io
import time
import zipfile

import httpx
import numpy as np
import pandas as pd
import pytest

from tests.server.helpers import Server


@pytest.mark.slow
def test_a_recording_is_listed_and_downloads_as_a_zip(tmp_path):
    # A server of its own with a few seconds of recording: the shared one's grows by 50 MB a minute.
    server = Server(tmp_path)
    try:
        time.sleep(2.0)  # a few segments
        listing = httpx.get(f"{server.url}/api/recordings").json()
        assert len(listing) == 1, "the server records into --record"
        newest = listing[0]
        assert newest["dt_ms"] == 0.5 and newest["bytes"] > 0 and newest["url"].endswith(newest["name"])
        assert 1.0 < newest["duration_s"] < 60.0  # the model time it covers, from the segments' footers
        assert httpx.get(f"{server.url}/api/status").json()["recorder"]["free_bytes"] > 0
        assert httpx.post(f"{server.url}/api/stimulus", json={"kind": "aversive"}).status_code == 202
        # For replay: a stretch as the stream's 10 ms frames, and the recording's events.
        stretch = httpx.get(f"{server.url}{newest['url']}/frames", params={"from_s": 0.5, "to_s": 1.5})
        bad = [
            httpx.get(f"{server.url}{newest['url']}/frames", params=p)
            for p in ({"from_s": 2, "to_s": 1}, {"to_s": 1000}, {"to_s": "nan"}, {"to_s": 1, "frame_ms": 0.1})
        ]
        unknown = httpx.get(f"{server.url}/api/recordings/nope/frames", params={"to_s": 1})
        time.sleep(0.5)
        events = httpx.get(f"{server.url}{newest['url']}/events").json()
        answer = httpx.get(f"{server.url}{newest['url']}", timeout=60)
    finally:
        server.stop()
    assert answer.status_code == 200 and answer.headers["content-type"] == "application/zip"
    with zipfile.ZipFile(io.BytesIO(answer.content)) as archive:
        names = archive.namelist()
        assert "meta.json" in names and "events.jsonl" in names
        segment = next(n for n in names if n.startswith("segments/") and n.endswith(".parquet"))
        (tmp_path / "seg.parquet").write_bytes(archive.read(segment))
    rows = pd.read_parquet(tmp_path / "seg.parquet")
    assert {"step", "t_ms", "v:A.E1", "spike:A.E1", "z1", "effort4", "x_cm"} <= set(rows.columns)
    assert (rows["step"].diff().dropna() == 1).all()  # every step of the segment, none skipped
    assert stretch.status_code == 200 and stretch.headers["content-type"] == "application/x-npz"
    frames = np.load(io.BytesIO(stretch.content))
    assert len(frames["t_ms"]) == 100 == int(stretch.headers["x-frames"])  # 1 s at 10 ms
    assert np.allclose(np.diff(frames["t_ms"]), 10.0)
    assert frames["v_mV"].shape == (100, len(frames["labels"])) and frames["spiked"].any()
    assert np.isfinite(frames["x_cm"]).all() and frames["z"].shape == (100, 4)
    assert [r.status_code for r in bad] == [422, 422, 422, 422]
    assert "at most 300 s" in bad[1].json()["detail"] and "dt (0.5 ms)" in bad[3].json()["detail"]
    assert unknown.status_code == 404
    assert [e["kind"] for e in events][:2] == ["start", "stimulus"] and all("t_ms" in e for e in events)


def test_a_recording_downloads_as_one_parquet_file_of_every_step_without_its_torn_segments(tmp_path):
    import pyarrow.parquet as pq
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.settings import Settings
    from tests.server.test_recording_frames import record

    folder = record(tmp_path / "recordings" / "20261217-120000")  # 6000 steps in 10 segments
    (folder / "segments" / "000004.parquet").write_bytes(b"PAR1 torn")
    (tmp_path / "recordings" / "20261217-130000" / "segments").mkdir(parents=True)
    settings = Settings(data_dir=tmp_path / "data", record_dir=tmp_path / "recordings")
    with TestClient(create_app(settings), base_url="http://127.0.0.1:8000") as client:
        answer = client.get(f"/api/recordings/{folder.name}", params={"format": "parquet"})
        empty = client.get("/api/recordings/20261217-130000", params={"format": "parquet"})
        wrong = client.get(f"/api/recordings/{folder.name}", params={"format": "csv"})
    assert answer.status_code == 200 and answer.headers["content-type"] == "application/vnd.apache.parquet"
    assert f'filename="{folder.name}.parquet"' in answer.headers["content-disposition"]
    (tmp_path / "all.parquet").write_bytes(answer.content)
    steps = pq.read_table(tmp_path / "all.parquet").to_pandas()
    assert len(steps) == 6000 - 600 and steps["step"].is_monotonic_increasing  # segment 4 (steps 2400-2999) out
    assert set(steps["step"]) == set(range(6000)) - set(range(2400, 3000))
    assert empty.status_code == 409 and "no segments" in empty.json()["detail"]
    assert wrong.status_code == 422


def test_the_list_survives_a_segment_renamed_while_it_counts_the_sizes(tmp_path, monkeypatch):
    # The recorder renames each finished segment from a temporary name: the list once answered 500 when the
    # rename fell between its listing of the files and their stat.
    from pathlib import Path

    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.settings import Settings
    from tests.server.test_recording_frames import record

    folder = record(tmp_path / "recordings" / "20261217-120000")
    (folder / "segments" / ".000099.parquet.partial").write_bytes(b"x" * 10)
    stat = Path.stat

    def renamed_meanwhile(path, **kwargs):
        if path.name.endswith(".partial") and kwargs == {}:
            raise FileNotFoundError(path)
        return stat(path, **kwargs)

    monkeypatch.setattr(Path, "stat", renamed_meanwhile)
    settings = Settings(data_dir=tmp_path / "data", record_dir=tmp_path / "recordings")
    with TestClient(create_app(settings), base_url="http://127.0.0.1:8000") as client:
        answer = client.get("/api/recordings")
    assert answer.status_code == 200 and answer.json()[0]["bytes"] > 0
