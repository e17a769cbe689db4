"""The Prefect engine migrates a new PREFECT_HOME's database once, before its temporary server starts."""

from __future__ import annotations

import sqlite3
import subprocess

import pytest

from pipeline import temp_server


@pytest.fixture
def home(tmp_path, monkeypatch):
    h = tmp_path / "prefect-home"
    monkeypatch.setenv("PREFECT_HOME", str(h))
    monkeypatch.delenv(temp_server.DB_URL_ENV, raising=False)
    monkeypatch.setenv("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    return h


def _tables(db) -> set[str]:
    with sqlite3.connect(db) as c:
        return {r[0] for r in c.execute("select name from sqlite_master where type = 'table'")}


@pytest.mark.slow  # Prefect's migration, twice
def test_a_new_home_is_migrated_once_and_again_when_its_database_is_gone(home):
    assert temp_server.migrate_database() is True
    db = home / "prefect.db"
    assert {"alembic_version", "flow_run", "task_run"} <= _tables(db)
    assert (home / temp_server.MIGRATED_STAMP).read_text().startswith("prefect ")
    assert temp_server.migrate_database() is False  # the stamp: no second migration
    db.unlink()
    assert temp_server.migrate_database() is True and "flow_run" in _tables(db)


def test_a_stamp_of_another_prefect_version_migrates_again(home, monkeypatch):
    ran = []
    monkeypatch.setattr(subprocess, "run", lambda cmd, **kw: ran.append(cmd) or
                        subprocess.CompletedProcess(cmd, 0, stderr=""))
    home.mkdir()
    (home / "prefect.db").write_bytes(b"")
    (home / temp_server.MIGRATED_STAMP).write_text("prefect 0.0.1 default\n")
    assert temp_server.migrate_database() is True and ran and ran[0][-4:] == ["server", "database", "upgrade", "-y"]
    assert temp_server.migrate_database() is False and len(ran) == 1  # stamped for this version now


def test_a_failed_migration_leaves_no_stamp(home, monkeypatch, caplog):
    monkeypatch.setattr(subprocess, "run", lambda cmd, **kw:
                        subprocess.CompletedProcess(cmd, 1, stderr="boom\nsqlite3.OperationalError: x\n"))
    assert temp_server.migrate_database() is True
    assert not (home / temp_server.MIGRATED_STAMP).exists()
    assert "sqlite3.OperationalError: x" in caplog.text
