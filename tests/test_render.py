"""Tests of the push-broom renderer (kaguyadem.scene.render): footprint integration and geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kaguyadem.scene import render

GSD = 10.0
K = math.tan(math.radians(15.0)) / GSD  # image lines per metre of height


def _linear_scene(s: int, height_m: float = 0.0):
    """Flat (or uniformly raised) ground, albedo linear in the ground coordinates."""
    ny, nx = 120 * s, 60 * s
    i = np.arange(ny, dtype=np.float64)[:, None]
    j = np.arange(nx, dtype=np.float64)[None, :]
    y_img = (i - (s - 1) / 2) / s  # image coordinate of fine row i
    x_img = (j - (s - 1) / 2) / s
    albedo = (1.0 + 0.004 * y_img + 0.006 * x_img).astype(np.float32)
    height = np.full((ny, nx), height_m, np.float32)
    lit = np.ones((ny, nx), np.float32)
    return height, albedo, lit


def _flat_reflectance(sun, view, incidence):
    one = np.ones((3, 3), np.float32)
    return float(render.reflectance(0 * one, GSD, one, one, sun, view, incidence)[1, 1])


@pytest.mark.parametrize("s", [1, 2, 3, 4])
@pytest.mark.parametrize("look", [1, -1])
def test_pixels_integrate_their_footprint_exactly(s, look):
    """A linear albedo field is reproduced at the pixel centres for any fractional origin."""
    height, albedo, lit = _linear_scene(s)
    sun = render.sun_vector(45.0, 120.0)
    start, col0 = 30.37, 10.61
    img = render.render_view(
        height,
        albedo,
        lit,
        spacing_m=GSD / s,
        oversample=s,
        sun=sun,
        incidence_deg=45.0,
        look_sign=look,
        k_px_per_m=K,
        start_line=start,
        n_lines=50,
        col0_px=col0,
        n_samples=30,
        strip_samples=16,
    )
    c = _flat_reflectance(sun, render.view_vector(look), 45.0)
    y = np.arange(50)[:, None] + start
    x = np.arange(30)[None, :] + col0
    expected = c * (1.0 + 0.004 * y + 0.006 * x)
    # measured: max relative error 2.3e-7 (float32 rounding)
    np.testing.assert_allclose(img, expected, rtol=6e-7)


@pytest.mark.parametrize("look", [1, -1])
def test_raised_ground_is_seen_displaced_along_the_look(look):
    """Ground raised by H is seen by a view looking toward +line at rows c - k H (and + for aft)."""
    s, h_m = 3, 150.0
    height, albedo, lit = _linear_scene(s, h_m)
    sun = render.sun_vector(30.0, 200.0)
    kw = dict(
        spacing_m=GSD / s,
        oversample=s,
        sun=sun,
        incidence_deg=30.0,
        look_sign=look,
        k_px_per_m=K,
        start_line=40.0,
        n_lines=40,
        col0_px=8.0,
        n_samples=20,
    )
    img = render.render_view(height, albedo, lit, **kw)
    c = _flat_reflectance(sun, render.view_vector(look), 30.0)
    ground = np.arange(40)[:, None] + 40.0 - look * K * h_m
    expected = c * (1.0 + 0.004 * ground + 0.006 * (np.arange(20)[None, :] + 8.0))
    np.testing.assert_allclose(img, expected, rtol=6e-7)  # measured: 1.5e-7
    rows, _ = render.truth_rows(
        height,
        oversample=s,
        look_sign=look,
        k_px_per_m=K,
        start_line=40.0,
        n_lines=40,
        col0_px=8.0,
        n_samples=20,
    )
    np.testing.assert_allclose((rows - 1.0) / s, np.broadcast_to(ground, (40, 20)), atol=1e-9)


def test_resample_columns_linear_and_exact_at_integers():
    field = np.arange(24, dtype=np.float32).reshape(2, 12) ** 2
    np.testing.assert_array_equal(
        render.resample_columns(field, np.array([0.0, 3.0, 11.0])), field[:, [0, 3, 11]]
    )
    mid = render.resample_columns(field, np.array([2.5]))
    np.testing.assert_allclose(mid[:, 0], 0.5 * (field[:, 2] + field[:, 3]))
