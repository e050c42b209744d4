"""Atomic writers: whole files or nothing, readable by the usual readers."""

from __future__ import annotations

import numpy as np
import pytest

from kaguyadem.io import atomic


def test_save_npz_round_trips_what_the_shards_hold(tmp_path):
    rng = np.random.default_rng(0)
    image = rng.normal(500, 50, (3, 64, 64)).astype(np.float32)
    image[0, :5, :5] = np.nan
    arrays = {
        "tc1": image,
        "mask": rng.integers(0, 2, (3, 64, 64), dtype=np.uint8),
        "rows": np.array([0, 64, 128], dtype=np.int32),
        "pair": np.array("02906S044E1273"),
    }
    path = tmp_path / "shard.npz"
    atomic.save_npz(path, **arrays)
    with np.load(path) as loaded:
        assert loaded.files == list(arrays)
        for name, value in arrays.items():
            assert loaded[name].dtype == value.dtype
            assert np.array_equal(loaded[name], value, equal_nan=value.dtype.kind == "f")
    assert [p.name for p in tmp_path.iterdir()] == ["shard.npz"]


def test_save_npz_failure_keeps_the_old_file_and_leaves_no_temp(tmp_path):
    path = tmp_path / "shard.npz"
    atomic.save_npz(path, a=np.arange(4))
    before = path.read_bytes()
    with pytest.raises(ValueError):  # object arrays would need pickles, which are refused
        atomic.save_npz(path, a=np.arange(3), b=np.array([{"x": 1}], dtype=object))
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["shard.npz"]


def test_a_killed_writers_temp_file_is_removed_by_the_next_write(tmp_path):
    # SIGKILL during a write leaves ".<name>.XXXX.tmp.<ext>" (and a GDAL sidecar) behind;
    # the next successful write of the same file removes them, and nothing of other files
    import os

    from kaguyadem.io import atomic

    stale = tmp_path / ".disparity.tif.abc123.tmp.tif"
    side = tmp_path / ".disparity.tif.abc123.tmp.tif.aux.xml"
    other = tmp_path / ".quality.tif.def456.tmp.tif"
    for f in (stale, side, other):
        f.write_bytes(b"partial")
        os.utime(f, (1_000_000_000, 1_000_000_000))
    atomic.write_bytes(tmp_path / "disparity.tif", b"whole")
    assert (tmp_path / "disparity.tif").read_bytes() == b"whole"
    assert not stale.exists() and not side.exists()
    assert other.exists()
    assert atomic.glob_escape("a[1]*?.tif") == "a[[]1][*][?].tif"
