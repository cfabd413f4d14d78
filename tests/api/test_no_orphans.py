"""After a ``kill -9`` of the web process nothing it started is left running: not the worker pool's
processes (fits, tuning), not the control process, not multiprocessing's resource tracker
(docs/safety.md, "No process left behind").

Real processes: a ``fesdash serve`` subprocess whose pool is made to start by a tuning request, then
SIGKILL. The pids (with their start times, so that a reused pid is not mistaken for a survivor) are
recorded before the kill."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import httpx
import pytest

from tests.conftest import free_port

pytestmark = pytest.mark.slow

#: How long the children get to go once the server is dead. They go in milliseconds (SIGKILL from the
#: kernel; the control process within a tick); this bound is for a loaded machine, not a speed claim.
GRACE_S = 10.0


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, start time in clock ticks) of a process, None if there is none."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return fields[0], int(fields[19])


def _descendants(pid: int) -> list[int]:
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        with contextlib.suppress(OSError):
            for child in (int(x) for x in (task / "children").read_text().split()):
                out += [child, *_descendants(child)]
    return out


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _survivors(recorded: dict[int, int]) -> list[int]:
    """The recorded processes still running (same pid and start time, and not a zombie)."""
    alive = []
    for pid, started in recorded.items():
        st = _stat(pid)
        if st is not None and st[1] == started and st[0] != "Z":
            alive.append(pid)
    return alive


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_kill_9_of_the_server_leaves_no_process_behind(tmp_path: Path) -> None:
    from fesdash.devices.participants import preset_json

    exe = shutil.which("fesdash", path=os.path.dirname(sys.executable)) or "fesdash"
    env = {k: v for k, v in os.environ.items() if not k.startswith("FESDASH_")}
    env.update({"FESDASH_DATA_DIR": str(tmp_path / "data"), "FESDASH_VIRTUAL_SPEED": "1"})
    subprocess.run([exe, "db", "upgrade"], env=env, check=True, capture_output=True)
    subprocess.run([exe, "user", "create", "ann", "--role", "clinician", "--password-stdin"], env=env,
                   input="long-password\n", text=True, check=True, capture_output=True)
    port, log = free_port(), tmp_path / "serve.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([exe, "serve", "--port", str(port)], env=env, stdout=out,
                                stderr=subprocess.STDOUT)
    recorded: dict[int, int] = {}
    try:
        c = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=120)
        deadline = time.monotonic() + 60
        while True:
            assert proc.poll() is None, log.read_text()[-3000:]
            with contextlib.suppress(httpx.HTTPError):
                if c.get("/api/health").status_code == 200:
                    break
            assert time.monotonic() < deadline, "server did not start: " + log.read_text()[-3000:]
            time.sleep(0.1)
        c.headers["X-CSRF-Token"] = c.post("/api/auth/login", json={
            "username": "ann", "password": "long-password"}).json()["csrf_token"]
        paper = preset_json("paper")
        r = c.post("/api/tune", json={"model": {k: paper[k] for k in ("irc", "lad", "tau")},
                                      "controller": "hybrid-adrc-paper"})
        assert r.status_code == 200, r.text  # answered by a pool worker, which now exists
        for pid in _descendants(proc.pid):
            st = _stat(pid)
            if st is not None:
                recorded[pid] = st[1]
        kinds = [_cmdline(pid) for pid in recorded]
        # the control process and the pool's worker (both spawned), and the resource tracker
        assert sum("spawn_main" in k for k in kinds) >= 2, kinds
        assert any("resource_tracker" in k for k in kinds), kinds
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + GRACE_S
        while _survivors(recorded) and time.monotonic() < deadline:
            time.sleep(0.05)
        left = {pid: _cmdline(pid) for pid in _survivors(recorded)}
        assert not left, f"left behind after kill -9 of the server: {left}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        for pid in _survivors(recorded):  # do not leave today's orphans on the shared machine
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)


def _pid() -> int:
    return os.getpid()


def _init_then_return(parent_pid: int) -> None:
    from fesdash.api.context import _worker_init

    _worker_init(parent_pid)
    sys.exit(3)  # reached only if the initializer let a worker without its parent go on


def test_a_worker_outlives_the_thread_that_started_it() -> None:
    """Linux sends the parent-death signal when the *thread* that forked a child ends, not the process.
    The pool's workers are started from request threads (anyio retires idle ones after 10 s) and from
    the station client's delivery thread; such a worker must keep working after that thread is gone."""
    from fesdash.api.context import _worker_init
    from fesdash.api.workers import worker_context

    pool = ProcessPoolExecutor(1, mp_context=worker_context(), initializer=_worker_init,
                               initargs=(os.getpid(),))
    try:
        first: dict[str, int] = {}
        t = threading.Thread(target=lambda: first.update(pid=pool.submit(_pid).result(timeout=60)))
        t.start()
        t.join()
        assert "pid" in first
        time.sleep(0.5)  # a signal sent at the thread's end would have arrived by now
        assert pool.submit(_pid).result(timeout=60) == first["pid"]
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def test_a_worker_whose_parent_is_already_gone_exits() -> None:
    """The check right after arming the signal: a worker whose parent died before that exits at once."""
    ctx = multiprocessing.get_context("spawn")
    p = ctx.Process(target=_init_then_return, args=(os.getpid() + 10_000_000,))  # never our pid
    p.start()
    p.join(timeout=60)
    assert p.exitcode == 0 and not p.is_alive()
