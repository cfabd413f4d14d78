from __future__ import annotations

import io
import sqlite3

from fesdash.cli import main
from fesdash.store.engine import make_engine, make_session_factory
from fesdash.store.repositories import users


def test_upgrade_then_create_user_then_backup(tmp_path, monkeypatch, capsys):
    assert main(["db", "upgrade"]) == 0
    monkeypatch.setattr("sys.stdin", io.StringIO("a-long-password\n"))
    assert main(["user", "create", "ann", "--role", "clinician", "--password-stdin"]) == 0
    url = f"sqlite:///{tmp_path / 'data' / 'fesdash.sqlite3'}"
    engine = make_engine(url)
    with make_session_factory(engine)() as db:
        u = users.get_user_by_name(db, "ann")
        assert u.role == "clinician" and u.password_hash.startswith("$argon2id$")
    from fesdash.api.auth.passwords import verify_password

    assert verify_password(u.password_hash, "a-long-password")
    assert not verify_password(u.password_hash, "wrong")
    engine.dispose()
    target = tmp_path / "backup.sqlite3"
    assert main(["db", "backup", str(target)]) == 0
    con = sqlite3.connect(target)
    assert con.execute("SELECT username FROM users").fetchall() == [("ann",)]
    con.close()
    assert main(["db", "backup", str(target)]) == 2
    assert "exists" in capsys.readouterr().err


def test_user_create_refuses_short_password_and_unmigrated_db(monkeypatch, capsys):
    monkeypatch.setattr("sys.stdin", io.StringIO("short\n"))
    assert main(["user", "create", "ann", "--role", "admin", "--password-stdin"]) == 2
    assert "password" in capsys.readouterr().err
    monkeypatch.setattr("sys.stdin", io.StringIO("long-enough-pw\n"))
    assert main(["user", "create", "ann", "--role", "admin", "--password-stdin"]) == 2
    assert "fesdash db upgrade" in capsys.readouterr().err
