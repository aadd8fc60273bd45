"""Take docs/dashboard.png: `cpgbot serve` on the simulated robot, its dashboard in headless Chromium.

    .venv/bin/python docs/screenshot.py [--settle 45]

Runs on free loopback ports, lets the plots fill for ``--settle`` seconds
(with the stimulus clicked half way, so both rings and the marks show),
checks that the robot is running, not faulted, and stops the server again.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from tempfile import TemporaryDirectory

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.server.helpers import Server, free_port  # noqa: E402
from tests.web.conftest import CHROMIUM, CHROMIUM_FLAGS, open_dashboard  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--settle", type=float, default=45.0, help="seconds of running before the picture")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "dashboard.png")
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    with TemporaryDirectory() as folder, sync_playwright() as p:
        server = Server(Path(folder), dashboard_port=free_port())
        try:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
            page = open_dashboard(browser, server.dashboard_url)
            time.sleep(args.settle / 2)
            page.get_by_role("button", name="Aversive stimulus").click()
            time.sleep(args.settle / 2)
            status = httpx.get(f"{server.url}/api/status").json()
            if status["state"] != "running":
                raise SystemExit(f"the robot is {status['state']} ({status.get('fault')}): no picture taken")
            close = page.locator(".mantine-Notification-closeButton")  # viser's note about software WebGL
            for k in range(close.count()):
                close.nth(k).click()
            time.sleep(1.0)
            page.screenshot(path=str(args.out))
            browser.close()
        finally:
            server.stop()
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
