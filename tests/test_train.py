"""Tests of kaguyadem.learn.train: loss goes down, resume, determinism, checkpoints, model files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from _toy_tiles import write_toy_dataset
from safetensors.torch import load_file

import kaguyadem.learn.train as train_mod
from kaguyadem.errors import CheckpointError, ConfigError
from kaguyadem.learn import train_loop
from kaguyadem.learn import train_val as train_val_mod
from kaguyadem.learn.models.features import make_inputs
from kaguyadem.learn.models.tiledata import TileCropStream, split_train_val
from kaguyadem.learn.tiles import assign_split
from kaguyadem.learn.train import train
from kaguyadem.learn.train_io import load_model

TINY = {"channels": [8, 16], "groups": 4, "aux": ["phase1_y", "phase2_y", "grad_y"]}
CFG = {
    "epochs": 2,
    "batch": 8,
    "crop": 32,
    "lr": 3e-3,
    "warmup_steps": 3,
    "val_fraction": 0.25,
    "model": TINY,
}


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return write_toy_dataset(tmp_path_factory.mktemp("toy"))


def _run(toy, out: Path, stats_json=None, resume=True, **over):
    cfg = {**CFG, **{k: v for k, v in over.items() if k != "method"}}
    return train(
        over.get("method", "unet"),
        toy["index_csv"],
        toy["tiles_dir"],
        stats_json or toy["stats_json"],
        out,
        config=cfg,
        threads=2,
        device="cpu",
        progress=False,
        resume=resume,
    )


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return load_file(str(path))


@pytest.fixture(scope="module")
def trained(toy, tmp_path_factory):
    out = tmp_path_factory.mktemp("run_a")
    return _run(toy, out)


def test_training_lowers_loss_and_writes_outputs(trained):
    log = trained.log
    assert list(log["epoch"]) == [1, 2]
    assert log["train_loss"].iloc[1] < log["train_loss"].iloc[0]
    assert log["val_loss"].iloc[1] < log["val_loss"].iloc[0]
    out = trained.out_dir
    for name in ["model.safetensors", "model.json", "train_log.csv", "loss.png"]:
        assert (out / name).stat().st_size > 0, name
    assert (out / "checkpoints" / "last.safetensors").is_file()
    meta = json.loads((out / "model.json").read_text())
    assert meta["method"] == "unet" and meta["epoch"] == 2
    assert meta["tables"] == ["q10", "q50"]
    assert meta["stats"]["residual_sd"] > 0 and meta["model_config"]["channels"] == [8, 16]
    assert meta["train"]["n_val_tiles"] > 0 and meta["ema"] is True
    csv = pd.read_csv(out / "train_log.csv")
    assert list(csv.columns) == [
        "epoch",
        "train_loss",
        "val_loss",
        "val_r",
        "val_slope",
        "lr",
        "seconds",
        "images_per_s",
    ]
    assert (csv["images_per_s"] > 0).all()
    # checkpoint JSON carries optimizer groups; tensors hold model, EMA and Adam moments
    ck = json.loads((out / "checkpoints" / "last.json").read_text())
    assert ck["epoch"] == 2 and ck["global_step"] == 2 * meta["train"]["steps_per_epoch"]
    keys = _weights(out / "checkpoints" / "last.safetensors").keys()
    assert any(k.startswith("opt.") and k.endswith("exp_avg") for k in keys)
    assert any(k.startswith("ema.") for k in keys)


def _crash(*a, **k):  # patched over plot_loss: called right after an epoch's checkpoint
    raise KeyboardInterrupt


def _assert_same_weights(a_path: Path, b_path: Path) -> None:
    a, b = _weights(a_path), _weights(b_path)
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_resume_after_interruption_equals_uninterrupted(toy, trained, tmp_path, monkeypatch):
    out = tmp_path / "run_b"
    real_plot = train_mod.plot_loss
    monkeypatch.setattr(train_mod, "plot_loss", _crash)
    with pytest.raises(KeyboardInterrupt):
        _run(toy, out)
    ck = json.loads((out / "checkpoints" / "last.json").read_text())
    assert ck["epoch"] == 1
    assert not (out / "model.safetensors").exists()
    monkeypatch.setattr(train_mod, "plot_loss", real_plot)
    res = _run(toy, out)
    assert list(res.log["epoch"]) == [1, 2]  # the epoch counter continued
    _assert_same_weights(trained.model_path, res.model_path)  # deterministic CPU run
    # a finished run resumed again does no more epochs and leaves the model's metadata as is
    before = json.loads((out / "model.json").read_text())
    again = _run(toy, out)
    assert again.stopped == "already_done" and again.epochs_done == 2
    after = json.loads((out / "model.json").read_text())
    assert after["train"]["stopped"] == before["train"]["stopped"] == "epochs"


def test_auto_resume_retrains_finished_or_stale_and_continues_interrupted(
    toy, trained, tmp_path, monkeypatch, caplog
):
    # a finished checkpoint (what --forcerun train finds): trained again from scratch
    out = tmp_path / "forced"
    out.mkdir()
    (out / "checkpoints").mkdir()
    for name in ("last.json", "last.safetensors"):
        src = trained.out_dir / "checkpoints" / name
        (out / "checkpoints" / name).write_bytes(src.read_bytes())
    with caplog.at_level("WARNING", logger="kaguyadem.learn.train"):
        res = _run(toy, out, resume="auto")
    assert "its training had finished; training afresh" in caplog.text
    assert res.stopped == "epochs" and list(res.log["epoch"]) == [1, 2]
    _assert_same_weights(trained.model_path, res.model_path)

    # an interrupted training of the same data continues (and equals the uninterrupted one)
    out = tmp_path / "interrupted"
    real_plot = train_mod.plot_loss
    monkeypatch.setattr(train_mod, "plot_loss", _crash)
    with pytest.raises(KeyboardInterrupt):
        _run(toy, out, resume="auto")
    monkeypatch.setattr(train_mod, "plot_loss", real_plot)
    caplog.clear()
    with caplog.at_level("WARNING", logger="kaguyadem.learn.train"):
        res = _run(toy, out, resume="auto")
    assert "afresh" not in caplog.text
    _assert_same_weights(trained.model_path, res.model_path)

    # new tiles (here: changed stats) under an unfinished checkpoint: trained afresh with
    # resume="auto"; refused with resume=True
    stats = json.loads(Path(toy["stats_json"]).read_text())
    stats["residual_sd"] *= 2
    new_stats = tmp_path / "stats.json"
    new_stats.write_text(json.dumps(stats))
    monkeypatch.setattr(train_mod, "plot_loss", _crash)
    out = tmp_path / "stale"
    with pytest.raises(KeyboardInterrupt):
        _run(toy, out, resume="auto")
    monkeypatch.setattr(train_mod, "plot_loss", real_plot)
    with pytest.raises(CheckpointError, match="other tiles"):
        _run(toy, out, stats_json=new_stats)
    caplog.clear()
    with caplog.at_level("WARNING", logger="kaguyadem.learn.train"):
        res = _run(toy, out, stats_json=new_stats, resume="auto")
    assert "trained on other tiles" in caplog.text and "last.json" in caplog.text
    fresh = _run(toy, tmp_path / "fresh", stats_json=new_stats, resume="auto")
    _assert_same_weights(fresh.model_path, res.model_path)


def test_corrupt_checkpoint_and_model_files_raise_checkpoint_error(toy, trained, tmp_path):
    out = tmp_path / "run_c"
    out.mkdir()
    ck_dir = out / "checkpoints"
    ck_dir.mkdir()
    src = trained.out_dir / "checkpoints"
    (ck_dir / "last.json").write_bytes((src / "last.json").read_bytes())
    data = (src / "last.safetensors").read_bytes()
    (ck_dir / "last.safetensors").write_bytes(data[: len(data) // 3])  # truncated
    with pytest.raises(CheckpointError) as err:
        _run(toy, out)
    msg = str(err.value)
    assert "last.safetensors" in msg and "\n" not in msg
    # an incompatible model config is refused, naming the JSON
    (ck_dir / "last.safetensors").write_bytes(data)
    with pytest.raises(CheckpointError, match="last.json"):
        _run(toy, out, model={"channels": [8, 16, 32], "groups": 4})
    (ck_dir / "last.json").write_text('{"format": "kaguyadem-checkpoint-1", "epo')
    with pytest.raises(CheckpointError, match="last.json"):
        _run(toy, out)
    # garbage model files
    mdir = tmp_path / "model"
    mdir.mkdir()
    (mdir / "model.json").write_bytes((trained.out_dir / "model.json").read_bytes())
    (mdir / "model.safetensors").write_bytes(b"\x00garbage" * 10)
    with pytest.raises(CheckpointError) as err:
        load_model(mdir)
    assert "model.safetensors" in str(err.value) and "\n" not in str(err.value)
    (mdir / "model.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="model.json"):
        load_model(mdir / "model.json")


def test_checkpoint_round_trip_same_output(trained):
    model, meta = load_model(trained.out_dir)
    again, _ = load_model(trained.out_dir / "model.safetensors")
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    tc1 = (200 + 20 * rng.normal(size=(2, 40, 24))).astype(np.float32)
    disp = (3 + 0.1 * rng.normal(size=(2, 40, 24))).astype(np.float32)
    batch = make_inputs(tc1, tc1 + 1, disp, None, meta["stats"], origin_yx=(8, 0))
    a = model.predict(batch)["residual"]
    b = again.predict(batch)["residual"]
    assert torch.equal(a, b) and float(a.abs().max()) > 0  # trained: not the zero init
    # the EMA weights were stored, not the raw ones
    ck = _weights(trained.out_dir / "checkpoints" / "last.safetensors")
    final = _weights(trained.model_path)
    k = next(iter(final))
    assert torch.equal(final[k], ck[f"ema.{k}"].to(final[k].dtype))


def test_tablecond_and_time_budget(toy, tmp_path):
    res = _run(
        toy,
        tmp_path / "tc",
        method="unet_tablecond",
        epochs=3,
        time_budget_min=1e-4,
        ema_decay=0.0,
    )
    assert res.stopped == "time_budget" and res.epochs_done == 1
    meta = json.loads(res.meta_path.read_text())
    assert meta["method"] == "unet_tablecond" and meta["uses_table"] is True
    assert meta["train"]["stopped"] == "time_budget" and meta["ema"] is False
    model, _ = load_model(res.out_dir)
    assert model.uses_table


def test_validation_split_grouped_and_never_test(toy):
    idx = toy["index"]
    tr, va = split_train_val(idx, 0.25, seed=0, tile_size=32)
    assert len(va) > 0 and len(tr) > 0
    assert set(tr["tile_id"]).isdisjoint(va["tile_id"])
    assert not (set(tr["split"]) | set(va["split"])) - {"train"}
    # all tables of a location (here: a pair, 3 training pairs -> row blocks) on one side
    key = lambda d: set(zip(d["pair"], d["row"] // 128, strict=True))  # noqa: E731
    assert key(tr).isdisjoint(key(va))
    stream = TileCropStream(tr, toy["tiles_dir"], toy["stats"], crop=16, seed=3)
    stream.set_epoch(1)
    first = [s["target"] for s in stream]
    stream.set_epoch(1)
    second = [s["target"] for s in stream]
    assert len(first) == len(tr)
    assert all(torch.equal(a, b) for a, b in zip(first, second, strict=True))
    stream.set_epoch(2)
    third = [s["target"] for s in stream]
    assert not all(torch.equal(a, b) for a, b in zip(first, third, strict=True))


def test_bad_config_and_method(toy, tmp_path):
    with pytest.raises(ConfigError, match="unknown training option"):
        _run(toy, tmp_path / "x", epoch=3)
    with pytest.raises(ConfigError, match="not trainable"):
        _run(toy, tmp_path / "y", method="lpf")
    cfg = train_loop.resolve_config("unet", {"lr": 1e-3, "warmup_steps": 10})
    lrs = [train_loop.learning_rate(cfg, s, 100, 0.0) for s in range(100)]
    assert lrs[0] == pytest.approx(1e-4) and max(lrs) <= 1e-3 + 1e-12
    assert all(a >= b for a, b in zip(lrs[10:], lrs[11:], strict=False))  # cosine decay
    assert lrs[-1] < 0.05 * 1e-3
    # a time budget anneals by elapsed time too
    timed = train_loop.resolve_config("unet", {"time_budget_min": 1.0})
    assert train_loop.learning_rate(timed, 60, 1000, 59.0) < 0.05 * timed["lr"]
    assert train_loop.resolve_config("unet", {"batch_size": 3})["batch"] == 3


def test_validation_on_a_held_out_val_pair_with_metrics(toy, tmp_path):
    index = assign_split(toy["index"].drop(columns="split"), min_test_pairs=1, val_pairs=1)
    assert set(index["split"]) == {"train", "val", "test"}
    by_pair = index.groupby("pair")["split"].nunique()
    assert (by_pair == 1).all()  # whole pairs on one side
    val_pair = index.loc[index["split"] == "val", "pair"].unique()
    res = train(
        "unet",
        index,
        toy["tiles_dir"],
        toy["stats_json"],
        tmp_path / "v",
        config={**CFG, "epochs": 1},
        threads=2,
        device="cpu",
        progress=False,
    )
    meta = json.loads(res.meta_path.read_text())
    assert meta["train"]["val_pairs"] == list(val_pair)
    assert val_pair[0] not in meta["train"]["train_pairs"]
    # every train tile trains (nothing of the train split is held out)
    assert meta["train"]["n_train_tiles"] == int((index["split"] == "train").sum())
    val = meta["train"]["val"]
    assert set(val) == {"loss", "r", "r2", "slope", "slope_target_on_pred"}
    assert np.isfinite(val["r"]) and np.isfinite(val["slope"])
    assert meta["train"]["slope_at_least_0_5"] == (val["slope"] >= 0.5)
    assert meta["train"]["collapsed"] == (val["slope"] < 0.5 * val["r"] ** 2)
    assert np.isfinite(res.log["val_r"].iloc[-1])


def test_prediction_metrics():
    t = np.linspace(-1, 1, 101)
    m = train_val_mod.prediction_metrics(0.5 * t, t)
    assert m["r"] == pytest.approx(1.0) and m["slope"] == pytest.approx(0.5)
    assert m["slope_target_on_pred"] == pytest.approx(2.0) and m["r2"] == pytest.approx(0.75)
    assert train_val_mod.prediction_metrics(np.zeros(101), t)["slope"] == 0.0


def _scripted_validation(monkeypatch, r2s: list[float]) -> None:
    """Make every validation return the next R^2 of ``r2s`` (the first: the untrained model)."""
    import kaguyadem.learn.train_val as val_mod

    scores = iter(r2s)

    def fake(*a, **k):
        r2 = next(scores)
        return {"loss": 1.0 - r2, "r": 0.5, "r2": r2, "slope": 0.5, "slope_target_on_pred": 1.0}

    monkeypatch.setattr(val_mod, "validate", fake)


def test_keep_best_selects_the_highest_validation_r2_untrained_included(
    toy, trained, tmp_path, monkeypatch
):
    # the normal case: a training that improves keeps its last epoch
    meta = json.loads(trained.meta_path.read_text())
    assert meta["train"]["selected_by"] == "highest validation R^2"
    assert meta["train"]["val"] == meta["train"]["last_val"]
    assert meta["train"]["selected_epoch"] == 2
    # epoch 1 validates best: its weights are the model file's, not epoch 2's
    _scripted_validation(monkeypatch, [0.0, 0.3, 0.1])
    res = _run(toy, tmp_path / "mid")
    meta = json.loads(res.meta_path.read_text())
    assert meta["train"]["selected_epoch"] == 1 and meta["train"]["val"]["r2"] == 0.3
    assert meta["train"]["last_val"]["r2"] == 0.1
    assert list(res.log["epoch"]) == [1, 2]  # the log keeps every epoch
    # ... and they are epoch 1's weights (kept in the checkpoint as best.*), not epoch 2's EMA
    ck = _weights(res.out_dir / "checkpoints" / "last.safetensors")
    model_w = _weights(res.model_path)
    for k, v in model_w.items():
        assert torch.equal(v, ck[f"best.{k}"]), k
    ema_k = [k for k in model_w if f"ema.{k}" in ck]
    assert ema_k and any(not torch.equal(model_w[k], ck[f"ema.{k}"]) for k in ema_k)
    # a training that only gets worse ends where it started: the untrained model
    _scripted_validation(monkeypatch, [0.2, 0.1, -0.5])
    res = _run(toy, tmp_path / "worse")
    meta = json.loads(res.meta_path.read_text())
    assert meta["train"]["selected_epoch"] == 0
    out_w = _weights(res.model_path)["out.weight"]
    assert torch.count_nonzero(out_w) == 0  # the zero-initialised head: predicts nothing
    # keep_best False: no validation before training, and the last epoch, whatever its score
    _scripted_validation(monkeypatch, [0.1, -0.5])
    last = _run(toy, tmp_path / "last", keep_best=False)
    meta = json.loads(last.meta_path.read_text())
    assert meta["train"]["selected_by"] == "last epoch" and meta["train"]["val"]["r2"] == -0.5
    _assert_same_weights(last.model_path, trained.model_path)


def test_keep_best_needs_a_gain_above_its_margin(toy, tmp_path, monkeypatch):
    # keep_best_min_gain (default 0.005): a gain of 0.004 in validation R^2 is noise
    for r2s, margin, selected in (
        ([0.2, 0.204, 0.204], None, 0),  # below the default margin: the untrained model stays
        ([0.2, 0.204, 0.21], None, 2),  # 0.21 beats 0.2 by more than 0.005
        ([0.2, 0.204, 0.204], 0.0, 1),  # no margin: the first of the equal highest
    ):
        _scripted_validation(monkeypatch, r2s)
        over = {} if margin is None else {"keep_best_min_gain": margin}
        res = _run(toy, tmp_path / f"m{len(list(tmp_path.iterdir()))}", **over)
        meta = json.loads(res.meta_path.read_text())
        assert meta["train"]["selected_epoch"] == selected, (r2s, margin)


def test_keep_best_survives_a_resume(toy, tmp_path, monkeypatch):
    real_plot = train_mod.plot_loss
    _scripted_validation(monkeypatch, [0.0, 0.3])
    monkeypatch.setattr(train_mod, "plot_loss", _crash)
    with pytest.raises(KeyboardInterrupt):
        _run(toy, tmp_path / "r")
    keys = _weights(tmp_path / "r" / "checkpoints" / "last.safetensors").keys()
    assert any(k.startswith("best.") for k in keys)
    monkeypatch.setattr(train_mod, "plot_loss", real_plot)
    _scripted_validation(monkeypatch, [0.1])  # the resumed run validates epoch 2 only
    res = _run(toy, tmp_path / "r")
    meta = json.loads(res.meta_path.read_text())
    assert meta["train"]["selected_epoch"] == 1 and meta["train"]["val"]["r2"] == 0.3
