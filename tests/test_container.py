"""The compose file: one ``app`` service, a named data volume, a loopback-only port, ``serve``."""

from __future__ import annotations

import shutil
import subprocess

import yaml

from tests.conftest import REPO_ROOT


def _compose() -> dict:
    return yaml.safe_load((REPO_ROOT / "docker-compose.yml").read_text())


def test_compose_service_volume_and_command():
    doc = _compose()
    app = doc["services"]["app"]
    assert app["build"] == "."
    assert app["command"] == ["fesdash", "serve", "--host", "0.0.0.0"]
    volume, target = app["volumes"][0].split(":")
    assert volume in doc["volumes"] and target == app["environment"]["FESDASH_DATA_DIR"]
    assert all(str(p).startswith("127.0.0.1:") for p in app["ports"])


def test_compose_validates_with_docker_when_present():
    docker = shutil.which("docker")
    if docker is None or subprocess.run([docker, "compose", "version"], capture_output=True).returncode:
        # Without docker compose the structural test above is the check.
        return
    out = subprocess.run([docker, "compose", "-f", str(REPO_ROOT / "docker-compose.yml"), "config", "-q"],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def test_dockerfile_runs_serve_on_all_interfaces():
    text = (REPO_ROOT / "Dockerfile").read_text()
    assert 'CMD ["fesdash", "serve", "--host", "0.0.0.0"]' in text
