"""Browser tests: a real ``fesdash serve`` on a free port, driven by Debian's Chromium through Playwright.

No browser can be downloaded here, so Playwright launches ``/usr/bin/chromium``. Without it the tests
skip with a message, except under ``CI=true``, where they fail (the CI installs it: .ci/ensure-chromium).

The server runs its virtual participant at ``FESDASH_VIRTUAL_SPEED`` = ``E2E_SPEED``, by default 0 (as
fast as the CPU allows, about 100 times real time here), so that a whole session (the max-voltage test,
identification, a step and a sine trial) takes seconds, not minutes. Speeds between 5 and 20 do not work
on a loaded 2-core machine: the loop's lateness limit (3 periods) is then 1.5 to 6 ms of wall time, and
the station rightly faults. The users are made with ``fesdash user create --password-stdin``.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.conftest import REPO_ROOT, free_port

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
E2E_SPEED = float(os.environ.get("FESDASH_E2E_SPEED", "0"))
ADMIN = ("admin", "violet-harbour-lantern")
CLINICIAN = ("clinician", "staple-sensible-cow")
# The tests take a screenshot of every screen. They refresh the committed ones of docs/user-guide.md only
# when asked (FESDASH_SCREENSHOTS_DIR=docs/screenshots make test), so a test run leaves the tree clean.
SCREENSHOTS = Path(os.environ.get("FESDASH_SCREENSHOTS_DIR", REPO_ROOT / "test-results" / "screenshots"))
VIEWPORT = {"width": 1280, "height": 800}
TABLET = {"width": 1024, "height": 768}


def _fesdash() -> str:
    return shutil.which("fesdash", path=os.path.dirname(sys.executable)) or "fesdash"


class Server:
    def __init__(self, base_url: str, proc: subprocess.Popen, data_dir: Path, env: dict[str, str],
                 log: Path) -> None:
        self.log = log
        self.base_url = base_url
        self.proc = proc
        self.data_dir = data_dir
        self.env = env

    @contextlib.contextmanager
    def client(self, user: tuple[str, str] = ADMIN) -> Iterator[httpx.Client]:
        """An httpx client logged in as ``user`` (cookie + CSRF header), for checks beside the browser."""
        with httpx.Client(base_url=self.base_url, timeout=120) as c:
            r = c.post("/api/auth/login", json={"username": user[0], "password": user[1]})
            r.raise_for_status()
            c.headers["X-CSRF-Token"] = r.json()["csrf_token"]
            yield c


def _wait_healthy(url: str, proc: subprocess.Popen, log: Path, timeout_s: float = 60) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"fesdash serve exited with {proc.returncode}:\n{log.read_text()[-4000:]}")
        try:
            if httpx.get(f"{url}/api/health", timeout=1).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise RuntimeError(f"fesdash serve did not answer within {timeout_s} s:\n{log.read_text()[-4000:]}")


def _require_chromium() -> None:
    if not CHROMIUM.exists():
        if os.environ.get("CI") == "true":
            pytest.fail("/usr/bin/chromium is missing: the CI must install Debian's chromium")
        pytest.skip("/usr/bin/chromium is missing (apt-get install chromium): browser tests skipped")


@contextlib.contextmanager
def run_server(root: Path, users: tuple[tuple[str, str, str], ...]) -> Iterator[Server]:
    """``fesdash db upgrade``, the users, then ``fesdash serve`` on a free port; stopped on exit."""
    data_dir = root / "data"
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("FESDASH_")}
    env.update({"FESDASH_DATA_DIR": str(data_dir), "FESDASH_VIRTUAL_SPEED": f"{E2E_SPEED:g}",
                "FESDASH_PORT": str(port), "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"})
    exe = _fesdash()
    subprocess.run([exe, "db", "upgrade"], env=env, check=True, capture_output=True, text=True, timeout=120)
    for name, password, role in users:
        subprocess.run([exe, "user", "create", name, "--role", role, "--password-stdin"], env=env, check=True,
                       input=password + "\n", capture_output=True, text=True, timeout=60)
    log = root / "serve.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([exe, "serve", "--port", str(port)], env=env, stdout=out,
                                stderr=subprocess.STDOUT, cwd=root)
    url = f"http://127.0.0.1:{port}"
    try:
        _wait_healthy(url, proc, log)
        yield Server(url, proc, data_dir, env, log)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """One station for the browser tests, with an admin and a clinician."""
    _require_chromium()
    with run_server(tmp_path_factory.mktemp("e2e"), ((*ADMIN, "admin"), (*CLINICIAN, "clinician"))) as srv:
        yield srv


@pytest.fixture(scope="session")
def browser(server: Server) -> Iterator[object]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def page(browser, server: Server) -> Iterator[object]:
    context = browser.new_context(viewport=VIEWPORT, base_url=server.base_url, accept_downloads=True)
    context.set_default_timeout(15_000)
    pg = context.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda exc: errors.append(str(exc)))
    pg.errors = errors
    try:
        yield pg
    finally:
        context.close()
    assert not errors, f"JavaScript errors on the page: {errors}"


def shot(page, name: str) -> None:
    """A screenshot for docs/user-guide.md (NAME.png in SCREENSHOTS)."""
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SCREENSHOTS / f"{name}.png"))


def login(page, user: tuple[str, str] = ADMIN) -> None:
    page.goto("/#/login")
    page.get_by_label("User name").fill(user[0])
    page.get_by_label("Password").fill(user[1])
    page.get_by_role("button", name="Log in").click()
    page.get_by_text(f"Logged in: {user[0]}").wait_for()
