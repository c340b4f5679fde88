import os
import subprocess
import sys

import pytest

from ggconv._allocator import HUGE_PAGES, exec_with_huge_pages, huge_page_environment


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the glibc tunable is Linux-only")
def test_huge_page_environment_adds_the_tunable_once():
    assert huge_page_environment({})["GLIBC_TUNABLES"] == HUGE_PAGES
    kept = huge_page_environment({"GLIBC_TUNABLES": "glibc.malloc.arena_max=2", "X": "1"})
    assert kept == {"GLIBC_TUNABLES": f"glibc.malloc.arena_max=2:{HUGE_PAGES}", "X": "1"}
    assert huge_page_environment({"GLIBC_TUNABLES": HUGE_PAGES}) is None


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the glibc tunable is Linux-only")
def test_exec_with_huge_pages_restarts_as_python_m_ggconv(monkeypatch):
    calls = []
    monkeypatch.setattr(os, "execve", lambda *args: calls.append(args))
    monkeypatch.delenv("GLIBC_TUNABLES", raising=False)
    exec_with_huge_pages(["info", "builtin:blob"])
    (path, argv, environ), = calls
    assert path == sys.executable and argv == [sys.executable, "-m", "ggconv", "info", "builtin:blob"]
    assert environ["GLIBC_TUNABLES"] == HUGE_PAGES
    monkeypatch.setenv("GLIBC_TUNABLES", HUGE_PAGES)   # the restarted process goes on
    exec_with_huge_pages(["info"])
    assert len(calls) == 1


def test_the_command_keeps_its_exit_status_through_the_restart(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "ggconv", "info", str(tmp_path / "missing.obj")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr.startswith("error:") and len(proc.stderr.splitlines()) == 1
