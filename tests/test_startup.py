import os
import subprocess
import sys

import pytest

from ggconv._startup import HUGE_PAGES, WAIT_POLICY, command_environment, exec_as_command


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the glibc tunable is Linux-only")
def test_the_command_environment_adds_the_tunable_once_and_keeps_the_users_settings():
    assert command_environment({}) == {"GLIBC_TUNABLES": HUGE_PAGES, "OMP_WAIT_POLICY": WAIT_POLICY}
    kept = command_environment(
        {"GLIBC_TUNABLES": "glibc.malloc.arena_max=2", "X": "1", "OMP_WAIT_POLICY": "ACTIVE"}
    )
    assert kept == {
        "GLIBC_TUNABLES": f"glibc.malloc.arena_max=2:{HUGE_PAGES}",
        "X": "1",
        "OMP_WAIT_POLICY": "ACTIVE",
    }
    assert command_environment({"GLIBC_TUNABLES": HUGE_PAGES, "OMP_WAIT_POLICY": "PASSIVE"}) is None
    assert command_environment({"GLIBC_TUNABLES": HUGE_PAGES}) == {
        "GLIBC_TUNABLES": HUGE_PAGES,
        "OMP_WAIT_POLICY": WAIT_POLICY,
    }


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the glibc tunable is Linux-only")
def test_the_command_restarts_itself_as_python_m_ggconv(monkeypatch):
    calls = []
    monkeypatch.setattr(os, "execve", lambda *args: calls.append(args))
    monkeypatch.delenv("GLIBC_TUNABLES", raising=False)
    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    exec_as_command(["info", "builtin:blob"])
    ((path, argv, environ),) = calls
    assert path == sys.executable and argv == [sys.executable, "-m", "ggconv", "info", "builtin:blob"]
    assert environ["GLIBC_TUNABLES"] == HUGE_PAGES and environ["OMP_WAIT_POLICY"] == WAIT_POLICY
    monkeypatch.setenv("GLIBC_TUNABLES", HUGE_PAGES)  # the restarted process goes on
    monkeypatch.setenv("OMP_WAIT_POLICY", WAIT_POLICY)
    exec_as_command(["info"])
    assert len(calls) == 1


def test_the_command_keeps_its_exit_status_through_the_restart(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "ggconv", "info", str(tmp_path / "missing.obj")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and proc.stderr.startswith("error:") and len(proc.stderr.splitlines()) == 1
