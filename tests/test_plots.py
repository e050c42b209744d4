"""Tests for kaguyadem.io.preview: preview thumbnails and the report's per-pair disparity sheet."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from kaguyadem.errors import ImageError, KaguyaDemError
from kaguyadem.io import preview
from kaguyadem.io.geotiff import write_geotiff
from kaguyadem.stages.report import disparity_sheet_stage

ROOT = Path(__file__).resolve().parents[1]


def _scene(shape=(320, 320), seed=0):
    rng = np.random.default_rng(seed)
    from scipy.ndimage import gaussian_filter

    dn = (400 + 80 * gaussian_filter(rng.normal(size=shape), 3)).astype(np.float32)
    disp = (12 + gaussian_filter(rng.normal(size=shape), 8) * 20).astype(np.float32)
    disp[:20, :30] = np.nan
    quality = np.clip(0.8 + gaussian_filter(rng.normal(size=shape), 2), 0, 1).astype(np.float32)
    return dn, disp, quality


def test_preview_is_a_small_thumbnail_png_or_jpeg(tmp_path):
    dn, disp, quality = _scene()
    # pixel noise on top: the worst case for the encoders
    noisy = disp + np.random.default_rng(1).normal(0, 0.3, disp.shape).astype(np.float32)
    for name in ("p.png", "p.jpg"):
        preview.disparity_preview(tmp_path / name, dn, noisy, quality, title="TC1 (SF008S_A)")
        image = cv2.imread(str(tmp_path / name))
        # three panels of PREVIEW_PANEL_PX with two 6 px gaps
        assert image.shape[1] == 3 * preview.PREVIEW_PANEL_PX + 12
        assert image.shape[0] < 2 * preview.PREVIEW_PANEL_PX
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "p.jpg").read_bytes()[:3] == b"\xff\xd8\xff"
    # measured 2026-12-15 on this noisy map: JPEG 55 KB, PNG 248 KB (a config/test.yaml preview:
    # JPEG 33 KB, PNG 93 KB; the old 360 px panels: ~570 KB PNG); the target is <= 60 KB
    jpeg_bytes, png_bytes = (tmp_path / "p.jpg").stat().st_size, (tmp_path / "p.png").stat().st_size
    assert jpeg_bytes < 60_000 and jpeg_bytes < png_bytes / 3
    preview.disparity_preview(tmp_path / "two.jpg", dn, disp, None, width=100)
    assert cv2.imread(str(tmp_path / "two.jpg")).shape[1] == 2 * 100 + 6
    with pytest.raises(KaguyaDemError):
        preview.disparity_preview(tmp_path / "p.gif", dn, disp)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.jpg", "p.png", "two.jpg"]


def test_disparity_sheet_differences_and_layout(tmp_path):
    _, ref, _ = _scene((96, 96))
    rng = np.random.default_rng(3)
    maps = {"uncompressed": ref}
    for i in range(9):
        maps[f"T{i}"] = ref + rng.normal(0, 0.05 * (i + 1), ref.shape).astype(np.float32)
    maps["T0"][50, 50] = np.nan
    rms = preview.disparity_sheet(tmp_path / "s.jpg", maps, title="pair", tile_px=64, columns=4)
    assert list(rms) == [f"T{i}" for i in range(9)]
    for i in range(9):
        diff = maps[f"T{i}"] - ref
        expected = math.sqrt(float(np.nanmean(diff.astype(np.float64) ** 2)))
        assert rms[f"T{i}"] == pytest.approx(expected, rel=1e-5)
    assert rms["T8"] > rms["T0"] > 0
    image = cv2.imread(str(tmp_path / "s.jpg"))
    # 10 tiles, 4 a row: 3 rows; 4 tiles of 64 px and 3 gaps of 6 px
    assert image.shape[1] == 4 * 64 + 3 * 6
    tile_h = 36 + 64 + 28  # two title lines, the map, the colour bar
    assert image.shape[0] == 24 + 3 * tile_h + 2 * 6
    # the same from a generator of (name, map): one map in memory at a time
    again = preview.disparity_sheet(
        tmp_path / "g.jpg", iter(maps.items()), title="pair", tile_px=64, columns=4
    )
    assert again == rms
    assert (tmp_path / "g.jpg").read_bytes() == (tmp_path / "s.jpg").read_bytes()
    with pytest.raises(KaguyaDemError):
        preview.disparity_sheet(tmp_path / "x.jpg", {"T0": ref})
    with pytest.raises(KaguyaDemError):  # the reference must come first
        preview.disparity_sheet(tmp_path / "x.jpg", {"T0": ref, "uncompressed": ref})
    with pytest.raises(ImageError):
        preview.disparity_sheet(tmp_path / "x.jpg", {"uncompressed": ref, "T0": ref[:10]})
    assert not (tmp_path / "x.jpg").exists()


def test_disparity_sheet_stage_from_geotiffs(tmp_path):
    _, ref, _ = _scene((64, 80))
    other = ref + 0.25
    write_geotiff(tmp_path / "u.tif", ref, units="px")
    write_geotiff(tmp_path / "t.tif", other, units="px")
    rms = disparity_sheet_stage(
        disparities=[str(tmp_path / "u.tif"), str(tmp_path / "t.tif")],
        variants=["uncompressed", "SF008S_A"],
        sheet=str(tmp_path / "sheet.jpg"),
        title="p",
    )
    assert rms == {"SF008S_A": pytest.approx(0.25, abs=1e-6)}
    assert cv2.imread(str(tmp_path / "sheet.jpg")).shape[1] == 2 * 128 + 6
    with pytest.raises(KaguyaDemError):
        disparity_sheet_stage(
            disparities=[str(tmp_path / "u.tif")], variants=["a", "b"], sheet="x.jpg"
        )


def test_importing_plots_does_not_import_opencv():
    code = "import sys, kaguyadem.io.preview; print('cv2' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "False"
