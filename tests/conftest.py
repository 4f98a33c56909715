"""Fixtures every test folder may use: the command line in process, and a child process's clean stop."""

from __future__ import annotations

import os
import signal
import subprocess

import pytest

from camnet.cli import main


@pytest.fixture
def cli(capsys):
    """Run `camnet ARGV` in this process: (exit code, stdout, stderr)."""

    def run(argv: list[str]) -> tuple[int, str, str]:
        code = 0
        try:
            main(argv)
        except SystemExit as e:
            code = int(e.code or 0)
        out = capsys.readouterr()
        return code, out.out, out.err

    return run


@pytest.fixture
def terminate():
    """SIGTERM a child started with `start_new_session=True` (its whole group), SIGKILL it after 10 s: its exit
    code, or None when it had to be killed."""

    def stop(p: subprocess.Popen) -> int | None:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
        try:
            return p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)
            return None

    return stop
