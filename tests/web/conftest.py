"""A headless Debian Chromium driven by Playwright, and a ``cpgbot serve`` with its dashboard."""

import shutil
import time

import pytest

from tests.server.helpers import Server, answers, free_port

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


@pytest.fixture(scope="session")
def chromium():
    from playwright.sync_api import sync_playwright

    if shutil.which(CHROMIUM) is None:
        pytest.fail(f"{CHROMIUM} is missing: `make test` installs Debian's chromium package")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
        yield browser
        browser.close()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """A failed browser test's report holds what each of its pages showed then (the server's log is added by
    tests/conftest.py): a wait that timed out says only what it waited for."""
    outcome = yield
    report = outcome.get_result()
    if report.when != "call" or not report.failed or "chromium" not in getattr(item, "funcargs", {}):
        return
    pages = [page for context in item.funcargs["chromium"].contexts for page in context.pages]
    for k, page in enumerate(pages):
        try:
            text = page.evaluate("() => document.body.innerText")
        except Exception as error:  # noqa: BLE001  (a page that cannot say is itself worth reporting)
            text = f"(its text could not be read: {type(error).__name__}: {error})"
        report.sections.append((f"what page {k} ({page.url}) showed at the failure", text[-4000:]))


@pytest.fixture(autouse=True)
def close_pages(request):
    """Close every page a test opened, also when it fails: a page left open keeps rendering (software WebGL) and
    slows every test after it."""
    yield
    if "chromium" in request.fixturenames:
        for context in request.getfixturevalue("chromium").contexts:
            context.close()


@pytest.fixture
def served(tmp_path_factory):
    """The server on the simulated robot with its dashboard, on free loopback ports: a fresh one per test."""
    srv = Server(tmp_path_factory.mktemp("dashboard"), dashboard_port=free_port())
    yield srv
    srv.stop()


# The 3D view at half resolution. Chromium draws WebGL in software here (SwiftShader), and a moving scene at
# 1600x1000 kept its GPU process on both cores: the page drew 4-6 frames/s, and a click took 2-26 s with one busy
# neighbour. At half resolution it draws about twice as many (benchmarks/page_frames.py). A GPU draws the full
# resolution.
DASHBOARD_QUERY = "?fixedDpr=0.5"


def wait_for_dashboard(url: str, timeout_s: float = 60) -> None:
    """Until the dashboard at ``url`` answers: its process starts beside the server's and may still be coming up
    when the server's API already answers (seen refusing a page in CI)."""
    deadline = time.monotonic() + timeout_s
    while not answers(url):
        assert time.monotonic() < deadline, f"the dashboard at {url} never answered"
        time.sleep(0.3)


def open_dashboard(browser, url, timeout_s=60, query=DASHBOARD_QUERY):
    """A new page on the dashboard at ``url + query`` (by default its 3D view at half resolution), once it shows
    the live connection."""
    wait_for_dashboard(url, timeout_s)
    page = browser.new_page(viewport={"width": 1600, "height": 1000})
    page.goto(url + query)
    page.get_by_text("Connected to").wait_for(timeout=timeout_s * 1000)
    return page
