"""Fixtures shared by the end-to-end tests."""

from __future__ import annotations

import subprocess

import pytest

from shared.wire.supervise import python_cmd


@pytest.fixture(scope="session")
def paper_run(tmp_path_factory):
    """The folder of one `nashteam run paper-office` (recorded and reported)."""
    d = tmp_path_factory.mktemp("rr")
    rd = d / "run"
    out = subprocess.run(python_cmd("run", "paper-office", "--run-dir", str(rd), "--timeout", "150"),
                         capture_output=True, text=True, timeout=220, cwd=d)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert "reports:" in out.stdout
    return rd
