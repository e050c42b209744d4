"""Interrupts and reruns: kill the workflow in the disparity and train stages (SIGINT to the
process group, SIGKILL of the main process), recover with the documented commands, and get
outputs identical to an uninterrupted run (compared by content with the Slurm test's
``tests/slurm/compare_outputs.py``); the same config and seed give identical results."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from conftest import run_snakemake, snakemake_cmd
from slurm.compare_outputs import compare_trees

pytestmark = pytest.mark.slow


def _start(workdir: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        snakemake_cmd(workdir, "--cores", "2"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
        start_new_session=True,
    )


def _wait_for(predicate, proc: subprocess.Popen, timeout: float = 600) -> None:
    start = time.time()
    while not predicate():
        if proc.poll() is not None:
            pytest.fail("the workflow ended before the interrupt point was reached")
        if time.time() - start > timeout:
            proc.kill()
            pytest.fail("interrupt point not reached in time")
        time.sleep(0.2)


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
        return True
    except ProcessLookupError:
        return False


def _wait_for_group(pgid: int, timeout: float = 300) -> None:
    """Wait until no process of the run is left (then kill what still is)."""
    deadline = time.time() + timeout
    while _group_alive(pgid) and time.time() < deadline:
        time.sleep(0.5)
    if _group_alive(pgid):
        os.killpg(pgid, signal.SIGKILL)


def _no_temp_files(root: Path) -> list[Path]:
    return [p for p in (root / "results").rglob(".*.tmp*")]


def test_interrupted_runs_recover_to_identical_outputs(e2e_run, tmp_path):
    work = tmp_path / "interrupted"
    work.mkdir()

    # 1. SIGINT to the whole process group while disparity jobs run
    proc = _start(work)
    _wait_for(lambda: any((work / "results" / "disparity").glob("*/*/disparity.tif")), proc)
    os.killpg(proc.pid, signal.SIGINT)
    proc.wait(timeout=300)
    assert proc.returncode != 0
    _wait_for_group(proc.pid)
    assert not (work / "results" / "summary.md").exists()

    # 2. recover, then SIGKILL the main process while a model trains
    unlock = run_snakemake(work, "--unlock")
    assert unlock.returncode == 0, unlock.stderr[-2000:]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        snakemake_cmd(work, "--cores", "2", "--rerun-incomplete"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
        start_new_session=True,
    )
    _wait_for(lambda: any((work / "logs" / "train").glob("*.log")), proc)
    time.sleep(1.0)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    _wait_for_group(proc.pid)  # jobs orphaned by the dead main process finish or die

    # 3. the documented recovery
    assert run_snakemake(work, "--unlock").returncode == 0
    done = run_snakemake(work, "--cores", "2", "--rerun-incomplete")
    assert done.returncode == 0, (done.stdout + done.stderr)[-4000:]
    assert not _no_temp_files(work)

    equal, problems = compare_trees(e2e_run / "results", work / "results")
    assert equal and not problems, problems[:20]
