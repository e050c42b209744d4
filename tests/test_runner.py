"""Tests for kaguyadem.runner: what a workflow job shows on the console and in its log."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

JOB = textwrap.dedent(
    """
    import logging, sys
    from types import SimpleNamespace
    from kaguyadem.errors import ImageError
    from kaguyadem.runner import run

    def main(mode):
        log = logging.getLogger("kaguyadem.job")
        log.info("progress 1/3")
        print("plain output")
        log.warning("few valid pixels")
        if mode == "error":
            raise ImageError("truncated image", "data/x.img")
        if mode == "crash":
            raise ZeroDivisionError("boom")
        return 0

    snakemake = SimpleNamespace(log=[sys.argv[2]], threads=1)
    run(main, snakemake, mode=sys.argv[1])
    """
)


def _job(tmp_path, mode):
    script = tmp_path / "job.py"
    script.write_text(JOB)
    log = tmp_path / "logs" / f"{mode}.log"
    out = subprocess.run(
        [sys.executable, str(script), mode, str(log)],
        cwd=ROOT,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
    )
    return out, log.read_text()


def test_console_gets_warnings_only_the_log_everything(tmp_path):
    out, log = _job(tmp_path, "ok")
    assert out.returncode == 0
    assert out.stdout == ""
    assert "few valid pixels" in out.stderr and "progress" not in out.stderr
    assert "plain output" not in out.stderr
    for text in ("progress 1/3", "plain output", "few valid pixels"):
        assert text in log


def test_errors_reach_the_console_and_the_log(tmp_path):
    out, log = _job(tmp_path, "error")
    assert out.returncode == 1
    assert "error: data/x.img: truncated image" in out.stderr.splitlines()
    assert "error: data/x.img: truncated image" in log.splitlines()
    out, log = _job(tmp_path, "crash")
    assert out.returncode == 1
    # an unexpected failure: its traceback on the console and in the log
    assert "ZeroDivisionError: boom" in out.stderr and "ZeroDivisionError: boom" in log
    assert "unexpected failure" in out.stderr


def test_malloc_reuses_freed_memory_unless_asked_not_to(monkeypatch):
    """glibc's malloc is told to keep freed blocks (a full frame's arrays are 120 MB each);
    ``KAGUYADEM_MALLOC=system`` leaves its defaults."""
    from kaguyadem.runner import reuse_freed_memory

    monkeypatch.setenv("KAGUYADEM_MALLOC", "system")
    assert reuse_freed_memory() is False
    monkeypatch.delenv("KAGUYADEM_MALLOC")
    import platform

    glibc = sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc"
    assert reuse_freed_memory() is glibc
