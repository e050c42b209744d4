"""Interrupts and reruns.

* A training killed after its first epoch checkpoint continues from that epoch: driven
  through :func:`kaguyadem.learn.train.train` in a subprocess that blocks right after writing the
  checkpoint and is then sent SIGINT (deterministic: no sleep decides where it stops).
* The workflow killed in the disparity stage (SIGINT to the process group) and in the train
  stage (the process group frozen once a partial checkpoint exists, then SIGKILLed) recovers
  with the documented commands; the recovered training continued from the checkpoint, and
  every output of the recovered run equals the uninterrupted run's (compared by content with
  the Slurm test's ``tests/slurm/compare_outputs.py``): the same config and seed give
  identical results. The interrupted runs go to ``train_all`` (both interrupts fall before
  it; the stages after it are the session's uninterrupted run's alone).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import pytest
import torch
import yaml
from _toy_tiles import write_toy_dataset
from conftest import TEST_CONFIG, run_snakemake, snakemake_cmd, subprocess_env
from safetensors.torch import load_file
from slurm.compare_outputs import compare_trees

import kaguyadem.learn.train as train_mod

TEST_CONFIG_DATA = yaml.safe_load(TEST_CONFIG.read_text())
from kaguyadem.learn.train_io import LOG_COLUMNS  # noqa: E402  (train_log.csv's columns)

# --------------------------------------------------------------------- train, in a subprocess
EPOCHS = 3
TRAIN_CFG = {
    "epochs": EPOCHS,
    "batch": 8,
    "crop": 32,
    "lr": 3e-3,
    "warmup_steps": 3,
    "val_fraction": 0.25,
    "model": {"channels": [8, 16], "groups": 4},
}

#: Runs ``train`` with ``resume="auto"`` (what the workflow does). With ``--block`` it stops
#: for good right after the first epoch's checkpoint (``plot_loss`` follows it) and touches
#: the ready file, so the parent can interrupt it at a known point.
CHILD = textwrap.dedent(
    """
    import json, sys, time
    from pathlib import Path
    import kaguyadem.learn.train as tm

    args = json.loads(sys.argv[1])
    if args["block"]:
        real_plot = tm.plot_loss

        def plot_then_block(*a, **k):
            real_plot(*a, **k)
            Path(args["ready"]).write_text("checkpoint written")
            time.sleep(600)

        tm.plot_loss = plot_then_block
    res = tm.train(
        "unet", args["index"], args["tiles"], args["stats"], args["out"],
        config=args["config"], threads=1, device="cpu", resume="auto", progress=True,
    )
    print("epochs_done", res.epochs_done, flush=True)
    """
)


def _default_sigint() -> None:
    """``preexec_fn``: SIGINT back to its default in the child, whatever the test runner's
    is (a shell's background job ignores SIGINT, and Python keeps an ignored SIGINT
    ignored; the child would never see the interrupt)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _train_child(toy: dict, out: Path, block: bool, ready: Path) -> subprocess.Popen:
    args = {
        "block": block,
        "ready": str(ready),
        "index": str(toy["index_csv"]),
        "tiles": str(toy["tiles_dir"]),
        "stats": str(toy["stats_json"]),
        "out": str(out),
        "config": TRAIN_CFG,
    }
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, json.dumps(args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=subprocess_env(),
        preexec_fn=_default_sigint,
    )


def test_killed_training_continues_from_its_checkpoint(tmp_path):
    toy = write_toy_dataset(tmp_path / "toy")
    out, ready = tmp_path / "model", tmp_path / "ready"
    ckpt = out / "checkpoints" / "last.json"

    # 1. train until the first checkpoint, then SIGINT
    child = _train_child(toy, out, block=True, ready=ready)
    try:
        deadline = time.time() + 300
        while not ready.exists():
            assert child.poll() is None, child.communicate()[1][-3000:]
            assert time.time() < deadline, "no checkpoint within 300 s"
            time.sleep(0.05)
        partial = json.loads(ckpt.read_text())
        assert partial["epoch"] == 1 < EPOCHS  # a partial checkpoint existed when killed
        child.send_signal(signal.SIGINT)
        _, err = child.communicate(timeout=60)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode != 0 and "KeyboardInterrupt" in err, err[-2000:]
    assert not (out / "model.safetensors").exists()

    # 2. the rerun continues from epoch 1: it trains epochs 2 and 3 only
    child = _train_child(toy, out, block=False, ready=ready)
    stdout, err = child.communicate(timeout=600)
    assert child.returncode == 0, err[-3000:]
    trained = [ln.split(":")[0] for ln in stdout.splitlines() if ln.startswith("unet epoch ")]
    assert trained == ["unet epoch 2/3", "unet epoch 3/3"], stdout[-2000:]
    assert f"epochs_done {EPOCHS}" in stdout
    log = pd.read_csv(out / "train_log.csv")
    assert list(log["epoch"]) == [1, 2, 3]
    # the first epoch's row is the checkpoint's, its timing included (a retrained epoch
    # would have measured its own)
    saved = partial["log"][0]
    assert set(saved) == set(LOG_COLUMNS)  # the checkpoint keeps the log's own columns
    first = {k: log.iloc[0][k] for k in saved}
    assert first == pytest.approx(saved, rel=1e-12, nan_ok=True)
    meta = json.loads((out / "model.json").read_text())
    assert meta["train"]["global_step"] == EPOCHS * meta["train"]["steps_per_epoch"]
    assert meta["train"]["seconds"] > partial["elapsed_s"]  # includes the killed run's time

    # 3. and ends where an uninterrupted training ends
    fresh = train_mod.train(
        "unet",
        toy["index_csv"],
        toy["tiles_dir"],
        toy["stats_json"],
        tmp_path / "fresh",
        config=TRAIN_CFG,
        threads=1,
        device="cpu",
        progress=False,
    )
    a, b = load_file(str(fresh.model_path)), load_file(str(out / "model.safetensors"))
    assert a.keys() == b.keys()
    for key in a:  # across processes the last bits may differ (tests/slurm/compare_outputs.py)
        assert torch.allclose(a[key], b[key], rtol=1e-4, atol=1e-6), key


# ------------------------------------------------------------------------ the workflow (slow)


#: The target the interrupted runs go to: every trained model (the stages up to training,
#: where both interrupts fall); what they make is compared with the uninterrupted run's.
TARGET = "train_all"


def _start(workdir: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        snakemake_cmd(
            workdir, "--cores", "2", *args, TARGET
        ),  # the target after --configfile's files
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=subprocess_env(),
        start_new_session=True,
        preexec_fn=_default_sigint,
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


def _freeze_between_writes(pgid: int, work: Path, tries: int = 200) -> None:
    """SIGSTOP the run's process group at a moment when no atomic write is in flight.

    The train job writes ``train_log.csv`` and ``loss.png`` right after its checkpoint; a
    SIGKILL in the middle of such a write leaves its hidden temporary file behind (no rerun
    removes it), which is not what this test is about. While a temporary file exists the
    group is let go on for 50 ms and frozen again.
    """
    for _ in range(tries):
        os.killpg(pgid, signal.SIGSTOP)
        if not _no_temp_files(work):
            return
        os.killpg(pgid, signal.SIGCONT)
        time.sleep(0.05)
    pytest.fail(f"a temporary file was always present in {tries} freezes")


def _epochs(method: str) -> int:
    return int(TEST_CONFIG_DATA["train"][method]["epochs"])


def _partial_checkpoints(work: Path) -> dict[str, dict]:
    """The models' checkpoint JSONs of an unfinished training (epoch < its epochs)."""
    out = {}
    for path in (work / "results" / "models").glob("*/checkpoints/last.json"):
        meta = json.loads(path.read_text())
        if meta["epoch"] < _epochs(path.parts[-3]):
            out[path.parts[-3]] = meta
    return out


@pytest.mark.slow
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

    # 2. recover, then kill the whole run while a model trains
    unlock = run_snakemake(work, "--unlock")
    assert unlock.returncode == 0, unlock.stderr[-2000:]
    proc = _start(work, "--rerun-incomplete")
    # freeze the whole run as soon as a checkpoint exists, then kill it: the checkpoint is
    # of an unfinished training (1 of 2 epochs in config/test.yaml)
    _wait_for(lambda: any((work / "results" / "models").glob("*/checkpoints/last.json")), proc)
    _freeze_between_writes(proc.pid, work)
    partial = _partial_checkpoints(work)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    _wait_for_group(proc.pid)
    assert partial, "the first checkpoint seen was already of a finished training"

    # 3. the documented recovery
    assert run_snakemake(work, "--unlock").returncode == 0
    done = run_snakemake(work, "--cores", "2", "--rerun-incomplete", TARGET)
    assert done.returncode == 0, (done.stdout + done.stderr)[-4000:]
    assert not _no_temp_files(work)

    # the recovered training continued from the checkpoint: its log's first rows are the
    # killed run's, their measured timings included (a retrained epoch measures its own)
    for method, meta in partial.items():
        log = pd.read_csv(work / "results" / "models" / method / "train_log.csv")
        assert list(log["epoch"]) == list(range(1, _epochs(method) + 1)), method
        for row, saved in zip(log.to_dict("records"), meta["log"], strict=False):
            assert set(saved) == set(LOG_COLUMNS), method
            got = {k: row[k] for k in LOG_COLUMNS}
            assert got == pytest.approx(saved, rel=1e-12, nan_ok=True), method

    # every file the recovered run made equals the uninterrupted run's (which went on to
    # the end: the files of the later stages are its only)
    equal, problems = compare_trees(e2e_run / "results", work / "results")
    later = f"only in {e2e_run / 'results'}: "
    assert not [p for p in problems if not p.startswith(later)], problems[:20]
    models = {str(p.relative_to(e2e_run / "results")) for p in
              (e2e_run / "results" / "models").glob("*/model.safetensors")}  # fmt: skip
    assert models and models <= set(equal), sorted(models - set(equal))
    assert any(p.startswith("disparity/") for p in equal)
