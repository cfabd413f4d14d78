"""``fesdash serve`` in a real subprocess, answering on 127.0.0.1."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time

import httpx

from tests.conftest import free_port


def test_serve_answers_health_on_loopback(tmp_path):
    port = free_port()
    exe = shutil.which("fesdash", path=os.path.dirname(sys.executable)) or "fesdash"
    env = {**os.environ, "FESDASH_DATA_DIR": str(tmp_path / "data"), "FESDASH_VIRTUAL_SPEED": "0"}
    proc = subprocess.Popen([exe, "serve", "--port", str(port)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 60
        body = None
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                r = httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=1)
                body = r.json()
                break
            except httpx.HTTPError:
                time.sleep(0.2)
        assert body is not None, proc.stdout.read() if proc.poll() is not None else "no answer"
        from fesdash import __version__

        assert body == {"status": "ok", "version": __version__}
        r = httpx.get(f"http://127.0.0.1:{port}/api/no-such-thing", timeout=2)
        assert r.status_code == 404 and r.headers["content-type"].startswith("application/json")
    finally:
        proc.terminate()
        proc.wait(timeout=20)
