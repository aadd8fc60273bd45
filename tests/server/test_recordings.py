"""Recordings against a real server: listed with their size, downloaded whole, readable by pandas."""

import io
import time
import zipfile

import httpx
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
