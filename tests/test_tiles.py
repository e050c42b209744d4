"""Tiles: rectification, tiling, the grouped split, the index and the statistics."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from _images import bright_texture as _texture
from scipy import ndimage

from kaguyadem.learn import tiles


def test_rectify_aligns_known_disparity():
    h, w = 120, 80
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    disp = (20.0 + 1.7 * np.sin(xx / 13.0) + 0.4 * np.cos(yy / 9.0)).astype(np.float32)
    big = _texture((h + 60, w), seed=1)
    # tc1[y, x] = tc2[y - d, x]: sample a smooth field at y - d for tc1, at y for tc2
    tc2 = big[: h + 40]
    tc1 = ndimage.map_coordinates(
        tc2.astype(np.float64), [yy - disp, xx], order=5, mode="nearest"
    ).astype(np.float32)
    inner = (slice(30, h - 10), slice(5, w - 5))
    gy = np.gradient(tc1.astype(np.float64), axis=0)[inner]

    def misalignment_px(d):
        err = (tiles.rectify(tc2, d)[inner] - tc1[inner]).astype(np.float64)
        assert np.isfinite(err).all()
        return float((err * gy).sum() / (gy * gy).sum())  # least-squares residual shift

    assert abs(misalignment_px(disp)) < 1.5e-4  # measured -5.07e-5 px
    # tc1(y - 0.3); measured -0.3225 (the linearised estimate overshoots by 0.0225 px)
    assert misalignment_px(disp + 0.3) == pytest.approx(-0.3, abs=0.03)


def test_rectify_invalid_sources_are_nan():
    tc2 = _texture((50, 30))
    tc2[20:25, 10:15] = np.nan
    disp = np.full((40, 30), 3.0, np.float32)
    disp[0, 0] = np.nan
    out = tiles.rectify(tc2, disp)
    assert np.isnan(out[0, 0])
    assert np.isnan(out[23 + 3, 12])  # source row 23 is invalid
    assert np.isfinite(out[10, 5])


def test_tile_origins_cover_edges():
    origins = tiles.tile_origins((300, 260), 128, 96)
    rows = sorted({r for r, _ in origins})
    cols = sorted({c for _, c in origins})
    assert rows == [0, 96, 172] and cols == [0, 96, 132]
    assert tiles.tile_origins((100, 100), 128, 64) == []


def _shard(pair, table, seed, invalid_block=False, size=32):
    h = w = 96
    tc1 = _texture((h, w), seed)
    tc2 = _texture((h + 10, w), seed + 100)
    disp_u = np.full((h, w), 4.0, np.float32)
    rng = np.random.default_rng(seed)
    disp_c = disp_u + rng.normal(0, 0.05, (h, w)).astype(np.float32)
    if invalid_block:
        disp_c[:48, :48] = np.nan
    q = np.arange(1, 65)
    return tiles.make_tiles(
        tc1,
        tc2,
        disp_c,
        disp_u,
        size=size,
        stride=32,
        min_valid_fraction=0.7,
        table_q=q,
        pair=pair,
        table=table,
    )


def test_invalid_heavy_tiles_are_dropped():
    arrays, info = _shard("p0", "T1", 0, invalid_block=True)
    assert info["n_candidates"] == 9
    assert info["n_dropped"] == 3 and info["n_tiles"] == 9 - info["n_dropped"]
    assert arrays["tc1"].shape == (info["n_tiles"], 32, 32)
    for k in range(info["n_tiles"]):
        assert arrays["mask"][k].mean() >= 0.7
    # the 0.05 px noise of disp_c; measured relative deviation 5.84e-5 (this seed)
    np.testing.assert_allclose(np.nanstd(arrays["residual"]), 0.05, rtol=1.75e-4)


def _build(tmp_path, n_pairs=6, tables=("T1", "T2"), **split):
    paths = []
    for i in range(n_pairs):
        for j, table in enumerate(tables):
            arrays, _ = _shard(f"p{i}", table, seed=10 * i + j)
            path = tmp_path / "shards" / f"p{i}" / f"{table}.npz"
            tiles.write_shard(path, arrays)
            paths.append(path)
    return tiles.build_index(paths, tmp_path, **split), paths


def test_index_matches_shards_and_split_is_grouped(tmp_path):
    (index, stats), paths = _build(tmp_path, test_fraction=0.2, min_test_pairs=2, seed=3)
    assert list(index.columns) == tiles.INDEX_COLUMNS
    for shard, rows in index.groupby("shard"):
        data = tiles.read_shard(tmp_path / shard)
        assert len(rows) == len(data["rows"])
        for _, row in rows.iterrows():
            k = row["shard_index"]
            assert (data["rows"][k], data["cols"][k]) == (row["row"], row["col"])
            assert row["mean_dn"] == pytest.approx(float(np.nanmean(data["tc1"][k])))
    sides = index.groupby("pair")["split"].nunique()
    assert (sides == 1).all()  # no pair on both sides
    assert index.loc[index["split"] == "test", "pair"].nunique() == 2
    assert stats["n_train"] + stats["n_test"] == len(index)
    # statistics come from the training split only
    train = index[index["split"] == "train"]
    res = np.concatenate(
        [
            tiles.read_shard(tmp_path / s)["residual"][g["shard_index"].to_numpy()].ravel()
            for s, g in train.groupby("shard")
        ]
    )
    # measured relative difference 2.1e-8 (float32 sums)
    assert stats["residual_sd"] == pytest.approx(float(np.nanstd(res)), rel=6e-8)


def test_same_seed_same_split_and_holdout(tmp_path):
    ids = [f"p{i}" for i in range(20)]
    a = tiles.test_pairs(ids, test_fraction=0.1, min_test_pairs=2, seed=5)
    assert a == tiles.test_pairs(list(reversed(ids)), test_fraction=0.1, min_test_pairs=2, seed=5)
    assert len(a) == 2
    assert a != tiles.test_pairs(ids, test_fraction=0.1, min_test_pairs=2, seed=6)
    frame = pd.DataFrame(
        {
            "tile_id": [f"{p}/{t}/0_0" for p in ids for t in "AB"],
            "pair": [p for p in ids for _ in "AB"],
            "table": list("AB") * 20,
        }
    )
    split = tiles.assign_split(
        frame, test_fraction=0.1, min_test_pairs=2, seed=5, holdout_tables=["B"]
    )
    assert set(split.loc[split["table"] == "B", "split"]) == {"test", "unused"}
    assert not ((split["table"] == "B") & (split["split"] == "train")).any()
    tile_split = tiles.assign_split(frame, by="tile", test_fraction=0.25, seed=1)
    again = tiles.assign_split(
        frame.sample(frac=1.0, random_state=0), by="tile", test_fraction=0.25, seed=1
    )
    assert tile_split.set_index("tile_id")["split"].equals(
        again.set_index("tile_id")["split"].loc[tile_split["tile_id"]]
    )


def test_evaluation_tiles_cover_every_table_and_alternate_pairs():
    rows = [
        {"tile_id": f"{p}/{t}/{k}", "pair": p, "table": t, "split": "test"}
        for p in ("pA", "pB")
        for t in ("T1", "T2", "T3")
        for k in range(4)
    ]
    rows += [{"tile_id": "pC/T1/0", "pair": "pC", "table": "T1", "split": "train"}]
    index = pd.DataFrame(rows)
    assert len(tiles.evaluation_tiles(index)) == 24  # all test tiles, no train tile
    sub = tiles.evaluation_tiles(index, max_tiles=3)
    assert sorted(sub["table"]) == ["T1", "T2", "T3"]
    assert set(sub["pair"]) == {"pA", "pB"}
    six = tiles.evaluation_tiles(index, max_tiles=6)
    assert (six.groupby("table")["pair"].nunique() == 2).all()
    assert six.equals(tiles.evaluation_tiles(index.sample(frac=1.0, random_state=1), max_tiles=6))


def test_split_draws_test_pairs_from_the_full_pair_list():
    ids = [f"p{i}" for i in range(6)]
    expected = set(tiles.test_pairs(ids, test_fraction=0.1, min_test_pairs=2, seed=0))
    present = [p for p in ids if p != sorted(expected)[0]]  # one test pair yielded no tile
    frame = pd.DataFrame(
        {"tile_id": [f"{p}/A/0_0" for p in present], "pair": present, "table": "A"}
    )
    split = tiles.assign_split(frame, test_fraction=0.1, min_test_pairs=2, seed=0, pair_ids=ids)
    assert set(split.loc[split["split"] == "test", "pair"]) == expected & set(present)
