"""CLI output into a pipe whose reader has gone (``vleo-hil scenario list | head``)."""

from __future__ import annotations

import os
import subprocess
import sys


def test_closed_pipe_ends_quietly() -> None:
    r, w = os.pipe()
    os.close(r)  # the reader is gone before the first line: every write fails with EPIPE
    try:
        proc = subprocess.run([sys.executable, "-m", "testbed.cli", "scenario", "list"],
                              stdout=w, stderr=subprocess.PIPE, text=True, timeout=60)
    finally:
        os.close(w)
    assert proc.returncode == 0
    assert proc.stderr == "", proc.stderr
