"""The service against a real uvicorn on loopback: status, control, websocket, uploads, restart, auth."""

import asyncio
import json
import time

import httpx
import numpy as np
import pytest
import websockets
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from tests.conftest import REAL_VIDEO

from .conftest import Server


def wait_until(predicate, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.1)
    return None


def test_status_and_network(server):
    status = httpx.get(f"{server.url}/api/status").json()
    assert status["state"] == "running" and status["robot"] == "sim" and status["direction"] == "forward"
    for key in ("sim_time_ms", "positions", "efforts", "active_module", "fault"):
        assert key in status
    assert {"dt_ms", "lateness_p50_us", "lateness_p99_us", "overruns"} <= set(status["loop"])
    network = httpx.get(f"{server.url}/api/network").json()
    assert network["labels"][0] == "A.E1" and "aversive" in network["labels"]
    assert {"pre": "A.E1", "post": "A.E2", "g_nS": 20.0} in network["synapses"]
    assert httpx.get(f"{server.url}/openapi.json").status_code == 200


def test_stimulus_reverses_within_a_gait_cycle(server):
    wait_until(lambda: httpx.get(f"{server.url}/api/status").json()["active_module"], 10)
    t0 = httpx.get(f"{server.url}/api/status").json()["sim_time_ms"]
    answer = httpx.post(f"{server.url}/api/stimulus", json={"kind": "aversive"})
    assert answer.status_code == 202
    assert answer.json() == {"kind": "aversive", "direction_before": "forward", "direction_expected": "reverse"}
    status = wait_until(lambda: (s := httpx.get(f"{server.url}/api/status").json())["direction"] == "reverse" and s,
                        25)  # fmt: skip
    assert status and status["sim_time_ms"] - t0 < 20_000.0
    back = httpx.post(f"{server.url}/api/stimulus")  # the body is optional
    assert back.status_code == 202 and back.json()["direction_expected"] == "forward"


def test_run_stop_start_and_params(server):
    stopped = httpx.post(f"{server.url}/api/run", json={"action": "stop"}).json()
    assert stopped["state"] == "stopped" and stopped["efforts"] == [0.0, 0.0, 0.0, 0.0]
    assert httpx.post(f"{server.url}/api/stimulus").status_code == 409
    assert httpx.post(f"{server.url}/api/run", json={"action": "start"}).json()["state"] == "running"
    assert httpx.put(f"{server.url}/api/params", json={"k_p": 120.0, "pwm_limit": 0.25}).json() == {
        "k_p": 120.0, "pwm_limit": 0.25}  # fmt: skip
    status = wait_until(lambda: (s := httpx.get(f"{server.url}/api/status").json())["k_p_pA"] == 120.0 and s, 5)
    assert status["pwm_limit"] == 0.25
    httpx.put(f"{server.url}/api/params", json={"k_p": 150.0, "pwm_limit": 0.3})


@pytest.mark.parametrize(
    ("method", "path", "body", "code", "needle"),
    [
        ("put", "/api/params", {"k_p": -5}, 422, "greater than or equal to 0"),
        ("put", "/api/params", {"pwm_limit": 0.9}, 422, "less than or equal to 0.5"),
        ("put", "/api/params", {"speed": 3}, 422, "Extra inputs"),
        ("post", "/api/run", {"action": "fly"}, 422, "'start', 'stop' or 'reset'"),
        ("post", "/api/stimulus", {"kind": "tickle"}, 422, "aversive"),
        ("get", "/api/mocap/000000000000", None, 404, "no mocap job"),
        ("get", "/api/recordings/nope", None, 404, "no recording"),
    ],
)
def test_bad_requests_get_clear_4xx(server, method, path, body, code, needle):
    answer = httpx.request(method.upper(), f"{server.url}{path}", json=body)
    assert answer.status_code == code and needle in answer.text
    assert httpx.get(f"{server.url}/api/status").status_code == 200


def test_malformed_json_is_422(server):
    answer = httpx.put(f"{server.url}/api/params", content=b"{k_p: ", headers={"content-type": "application/json"})
    assert answer.status_code == 422 and "JSON" in answer.text


async def _clients(url, n, rate_hz, seconds, idle_clients=1):
    counts, orders = [0] * n, [True] * n

    async def reader(k):
        last = -1
        async with websockets.connect(f"{url}?rate_hz={rate_hz}", max_queue=4) as ws:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                message = json.loads(await asyncio.wait_for(ws.recv(), 5))
                if message["seq"] <= last:
                    orders[k] = False
                last = message["seq"]
                counts[k] += 1

    async def idler():
        async with websockets.connect(f"{url}?rate_hz=100", max_queue=1):
            await asyncio.sleep(seconds + 0.5)  # connected, never reads

    await asyncio.gather(*(reader(k) for k in range(n)), *(idler() for _ in range(idle_clients)))
    return counts, orders


def test_fifty_websocket_clients_get_their_frames_in_order(server):
    ws_url = server.url.replace("http", "ws") + "/ws/state"
    counts, orders = asyncio.run(_clients(ws_url, n=50, rate_hz=50, seconds=20.0))  # plus one that never reads
    assert all(orders)
    assert min(counts) >= 0.9 * 50 * 20.0, counts
    status = httpx.get(f"{server.url}/api/status").json()
    assert status["state"] == "running" and status["fault"] is None
    print(f"loop lateness during the load: p99 {status['loop']['lateness_p99_us']:.1f} us "
          f"({status['loop']['scheduling']})")


def test_websocket_frame_schema_and_rate_bounds(server):
    async def one():
        async with websockets.connect(server.url.replace("http", "ws") + "/ws/state?rate_hz=10") as ws:
            return json.loads(await ws.recv())

    frame = asyncio.run(one())
    assert frame["schema"] == 1 and len(frame["v"]) == 34 and len(frame["positions"]) == 4
    assert set(frame["modules"]) == {"A", "B", "C", "D", "rA", "rB", "rC", "rD"}
    for key in ("t_ms", "spikes", "efforts", "direction", "state", "seq"):
        assert key in frame
    markers = np.array(frame["markers_cm"])  # the simulated robot's markers: rear at the body's x
    assert markers.shape == (3, 2) and markers[2, 0] == pytest.approx(frame["x_cm"], abs=1e-3)
    assert markers[0, 0] - markers[2, 0] == pytest.approx(9.0, abs=0.5)

    async def too_fast():
        async with websockets.connect(server.url.replace("http", "ws") + "/ws/state?rate_hz=500") as ws:
            await ws.recv()

    with pytest.raises(websockets.ConnectionClosed) as info:
        asyncio.run(too_fast())
    assert "rate_hz must lie in 10-100" in str(info.value)


def wait_job(url, job_id, timeout=120):
    return wait_until(lambda: (j := httpx.get(f"{url}/api/mocap/{job_id}").json())["status"] in ("done", "failed")
                      and j, timeout)  # fmt: skip


def test_upload_gives_the_true_speed(server, walk_video):
    video, truth = walk_video
    with open(video, "rb") as f:
        answer = httpx.post(f"{server.url}/api/mocap", files={"file": ("walk.mp4", f, "video/mp4")}, timeout=60)
    assert answer.status_code == 202, answer.text
    job = wait_job(server.url, answer.json()["id"])
    assert job["status"] == "done", job
    speed = job["result"]["summary"]["speed_cm_per_min"]
    assert speed == pytest.approx(truth, rel=0.05)
    tracks = httpx.get(f"{server.url}{job['result']['files']['tracks.csv']}")
    assert tracks.status_code == 200 and tracks.text.startswith("frame,t_s,marker")
    assert httpx.get(f"{server.url}{job['result']['files']['traces.png']}").content[:4] == b"\x89PNG"
    assert httpx.get(f"{server.url}/api/status").json()["state"] == "running"


def test_raw_streamed_upload_works_too(server, walk_video):
    video, truth = walk_video
    with open(video, "rb") as f:
        answer = httpx.post(f"{server.url}/api/mocap", content=f, headers={"x-filename": "walk.mp4"}, timeout=60)
    assert answer.status_code == 202
    job = wait_job(server.url, answer.json()["id"])
    assert job["result"]["summary"]["speed_cm_per_min"] == pytest.approx(truth, rel=0.05)
    newest = httpx.get(f"{server.url}/api/mocap", params={"limit": 1}).json()
    assert [j["id"] for j in newest] == [job["id"]] and newest[0]["status"] == "done"
    assert httpx.get(f"{server.url}/api/mocap", params={"limit": 0}).status_code == 422


def test_the_dashboards_pages_may_upload_straight_to_the_api(server):
    ask = {"Access-Control-Request-Method": "POST", "Access-Control-Request-Headers": "x-filename,content-type"}
    allowed = httpx.options(f"{server.url}/api/mocap", headers={"Origin": "http://robot.local:8080", **ask})
    assert allowed.status_code == 200 and allowed.headers["access-control-allow-origin"] == "http://robot.local:8080"
    assert "access-control-allow-credentials" not in allowed.headers  # tokens travel in headers only
    other = httpx.options(f"{server.url}/api/mocap", headers={"Origin": "http://evil.example", **ask})
    assert "access-control-allow-origin" not in other.headers


@pytest.mark.parametrize(
    ("content", "code", "needle"),
    [
        (b"", 422, "the file is empty"),
        (bytes(np.random.default_rng(1).integers(0, 256, 40_000, dtype=np.uint8)), 422, "not a video"),
        (b"\0" * (31 * 1024 * 1024), 413, "limit"),
    ],
)
def test_bad_uploads_are_refused(server, content, code, needle):
    answer = httpx.post(f"{server.url}/api/mocap", files={"file": ("clip.mp4", content, "video/mp4")}, timeout=60)
    assert answer.status_code == code and needle in answer.text
    assert httpx.get(f"{server.url}/api/status").json()["state"] == "running"


def test_truncated_video_is_refused(server, walk_video):
    video, _ = walk_video
    data = video.read_bytes()
    answer = httpx.post(f"{server.url}/api/mocap", files={"file": ("cut.mp4", data[: len(data) // 3])}, timeout=60)
    assert answer.status_code == 422 and ("not a video" in answer.text or "no decodable frame" in answer.text)


def test_video_without_magenta_fails_with_a_reason(server):
    with open(REAL_VIDEO, "rb") as f:
        answer = httpx.post(f"{server.url}/api/mocap", files={"file": ("ball.mp4", f)}, timeout=60)
    job = wait_job(server.url, answer.json()["id"])
    assert job["status"] == "failed" and "no markers found" in job["error"]


def test_finished_job_survives_a_restart(tmp_path, walk_video):
    video, truth = walk_video
    first = Server(tmp_path)
    try:
        with open(video, "rb") as f:
            job_id = httpx.post(f"{first.url}/api/mocap", files={"file": ("w.mp4", f)}, timeout=60).json()["id"]
        assert wait_job(first.url, job_id)["status"] == "done"
    finally:
        first.stop()
    second = Server(tmp_path)
    try:
        job = httpx.get(f"{second.url}/api/mocap/{job_id}").json()
        assert job["status"] == "done"
        assert job["result"]["summary"]["speed_cm_per_min"] == pytest.approx(truth, rel=0.05)
        assert httpx.get(f"{second.url}/api/recordings").json()  # recordings of both runs are listed
    finally:
        second.stop()


def test_token_is_required_off_loopback(tmp_path):
    settings = Settings(host="192.0.2.10", token="s3cret-token", data_dir=tmp_path, record_dir=None)
    with TestClient(create_app(settings)) as client:
        assert client.get("/api/status").status_code == 200  # reads stay open by default
        assert client.post("/api/stimulus").status_code == 401
        assert client.put("/api/params", json={"k_p": 100}).status_code == 401
        assert client.post("/api/mocap", content=b"x").status_code == 401
        wrong = {"Authorization": "Bearer nope-nope-nope"}
        assert client.post("/api/run", json={"action": "stop"}, headers=wrong).status_code == 401
        right = {"Authorization": "Bearer s3cret-token"}
        assert client.post("/api/run", json={"action": "stop"}, headers=right).status_code == 200
    generated = Settings(host="192.0.2.10", data_dir=tmp_path)
    assert generated.token and generated.generated_token
    assert Settings(host="127.0.0.1").token is None
