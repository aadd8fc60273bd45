"""``cpgbot serve --camera FILE``: the robot tracked live, its speed in the status, the frames and on the page."""

import json
import time
from pathlib import Path

import cv2
import httpx
import numpy as np
import pandas as pd
import pytest
import websockets.sync.client

from mocap.render import RenderSettings, render_video
from tests.gait import scripted_gait
from tests.server.helpers import Server, free_port, wait_until
from tests.web.conftest import open_dashboard

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture(scope="module")
def camera_server(tmp_path_factory):
    folder = tmp_path_factory.mktemp("camera")
    t_s = np.arange(40 * 30) / 30.0  # 40 s: the 20 s speed window fits well before the file starts again
    settings = RenderSettings(width=640, height=360, px_per_cm=15.0, origin_px=(150.0, 190.0), marker_bgr=(55, 35, 240))
    render_video(scripted_gait(t_s), t_s, folder / "overhead.mp4", folder / "truth.csv", settings)
    srv = Server(folder, dashboard_port=free_port(), args=("--autostart", "--camera", str(folder / "overhead.mp4")))
    yield srv
    srv.stop()


def _camera(server) -> dict:
    return httpx.get(f"{server.url}/api/status").json()["camera"]


def test_the_live_speed_reaches_the_status_the_frames_and_the_preview(camera_server):
    camera = wait_until(lambda: (c := _camera(camera_server)).get("speed_cm_per_min") is not None and c, 40)
    assert camera, f"no live speed within 40 s: {_camera(camera_server)}"
    assert camera["state"] == "tracking" and camera["color"]["source"] == "calibrated"
    assert 1.5 < camera["speed_cm_per_min"] < 6.0  # the scripted gait's speed (cm/min)
    with websockets.sync.client.connect(camera_server.url.replace("http", "ws") + "/ws/state") as ws:
        frames = [m for m in (json.loads(ws.recv(timeout=5)) for _ in range(20)) if m["type"] == "frame"]
        delays = [time.time() - f["camera"]["captured_unix_s"] for f in frames]
    assert frames and all(f["camera"]["speed_cm_per_min"] is not None for f in frames)
    assert len(frames[-1]["camera"]["markers_cm"]) == 3
    assert min(delays) < 0.5  # from the camera's frame to the websocket, with ten snapshots a second
    preview = httpx.get(f"{camera_server.url}/api/camera.jpg")
    assert preview.status_code == 200 and preview.headers["content-type"] == "image/jpeg"
    assert cv2.imdecode(np.frombuffer(preview.content, np.uint8), cv2.IMREAD_COLOR).shape[:2] == (270, 480)
    status = httpx.get(f"{camera_server.url}/api/status").json()
    assert status["state"] == "running" and status["fault"] is None  # the robot's loop never waited for it
    # The recording holds the camera's track beside the steps, in model time as well as wall time; read before
    # the loop's time it must not pass (the camera goes on writing rows).
    track = pd.read_csv(Path(status["recorder"]["folder"]) / "camera.csv")
    status = httpx.get(f"{camera_server.url}/api/status").json()
    tracked = track[track.state == "tracking"]
    assert len(tracked) > 50 and tracked.speed_cm_per_min.notna().any()
    assert tracked.t_ms.is_monotonic_increasing and tracked.t_ms.iloc[-1] <= status["sim_time_ms"]
    assert tracked[["rear_x_cm", "rear_y_cm"]].notna().all().all()


def test_the_page_shows_the_live_speed_and_the_camera(chromium, camera_server):
    wait_until(lambda: _camera(camera_server).get("speed_cm_per_min") is not None, 40)
    page = open_dashboard(chromium, camera_server.dashboard_url)
    page.get_by_role("tab", name="Robot").click()
    page.get_by_text("Forward speed (live camera)").wait_for(timeout=30_000)
    page.wait_for_function(
        "() => /Live camera: tracking · forward speed [+-]\\d+\\.\\d\\d cm\\/min/.test(document.body.innerText)",
        timeout=30_000,
    )
    page.locator('img[alt="the live camera\'s last frame"]').wait_for(timeout=30_000)
    page.close()
