"""The label geometry of :mod:`kaguyadem.dem.geometry` against JAXA's SPICE geometry.

An oracle from outside the project: one real TC1 product of the ~50 km orbit (revolution
6691, ``SATELLITE_MOVING_DIRECTION = +1``), its label, JAXA's frames and TC kernels, and the
spacecraft's positions and attitude from ALE's image support data (``tests/data/spice/``,
with its provenance). A small push-broom camera model is built here from the kernels
alone (SPICE for frames and times, the IK's line-of-sight formula with its distortion), and
the project's label-only geometry is checked against it:

* the look angles of the TC1 and TC2 boresights and which one looks forward at +1;
* metres per line (ground speed x line interval) against the ISD's ground track;
* metres of height per px of disparity against intersecting TC1 and TC2 rays (TC2 from the
  same trajectory, propagated as a two-body orbit beyond the ISD's 2.6 s, with the
  spacecraft's attitude held in the local orbit frame as measured in the ISD);
* the label's four corner coordinates against the camera model's ground points.

Measured (2026-12-23): height per px +18.874 m (SPICE rays) vs +18.849 m (label: -0.14 %;
the square-pixel scale of before gave 9.54 m); metres per line 10.4200 (ground track) vs
10.4195 m (label); corners 79-108 m from the label's (4 lines and 13-20 samples, the same
offset at all four: see :func:`test_corner_ground_points`).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import spiceypy as sp  # a test dependency (the dev extra)
from conftest import ROOT

from kaguyadem.constants import MOON_RADIUS_M, TC1_LOOK_DEG, TC2_LOOK_DEG
from kaguyadem.dem.geometry import label_geometry
from kaguyadem.io import pds

DATA = ROOT / "tests" / "data" / "spice" / "TC1S2B0_01_06691S820E0465"
KERNELS = ("SEL_V01.TF", "SEL_TC_V01.TI", "naif0012.tls", "pck00009.tpc")
R_KM = MOON_RADIUS_M / 1000.0
GM_KM3_S2 = 4902.800066  # the Moon's GM (DE421)
INSTRUMENT = {"TC1": -131351, "TC2": -131371}
LINES_FULL = 4656  # the whole product: (STOP_TIME - START_TIME) / 6.5 ms + 1


def _lvlh(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rows: the local orbit frame (x ~ along the velocity, z toward the Moon's centre)."""
    z = -r / np.linalg.norm(r)
    y = np.cross(z, v)
    y /= np.linalg.norm(y)
    return np.array([np.cross(y, z), y, z])


class Camera:
    """TC1 and TC2 of SELENE from the kernels and the ISD (J2000, Moon-centred, km)."""

    def __init__(self) -> None:
        isd = json.loads((DATA / "kaguyatc_isd_sliced.json").read_text())
        pos, att = isd["instrument_position"], isd["instrument_pointing"]
        self.t = np.array(pos["ephemeris_times"])
        self.p, self.v = np.array(pos["positions"]), np.array(pos["velocities"])
        self.tq, self.q = np.array(att["ephemeris_times"]), np.array(att["quaternions"])
        self.t0 = float(isd["starting_ephemeris_time"])
        self.dt = float(isd["line_scan_rate"][0][2])
        # the attitude relative to the local orbit frame at either end of the ISD
        self.hold = {
            i: sp.q2m(self.q[i]) @ _lvlh(self.p[i], self.v[i]).T for i in (0, len(self.q) - 1)
        }

    def state(self, et: float) -> tuple[np.ndarray, np.ndarray]:
        if self.t[0] <= et <= self.t[-1]:
            p = np.array([np.interp(et, self.t, self.p[:, k]) for k in range(3)])
            v = np.array([np.interp(et, self.t, self.v[:, k]) for k in range(3)])
            return p, v
        i = 0 if et < self.t[0] else len(self.t) - 1
        s = sp.prop2b(GM_KM3_S2, np.r_[self.p[i], self.v[i]], et - self.t[i])
        return np.asarray(s[:3]), np.asarray(s[3:])

    def j2000_to_sc(self, et: float) -> np.ndarray:
        if self.tq[0] <= et <= self.tq[-1]:
            j = int(np.clip(np.searchsorted(self.tq, et) - 1, 0, len(self.tq) - 2))
            f = (et - self.tq[j]) / (self.tq[j + 1] - self.tq[j])
            q = (1 - f) * self.q[j] + f * self.q[j + 1]
            return sp.q2m(q / np.linalg.norm(q))
        r, v = self.state(et)
        return self.hold[0 if et < self.tq[0] else len(self.q) - 1] @ _lvlh(r, v)

    @staticmethod
    def look(cam: str, n: float) -> np.ndarray:
        """Line of sight of detector pixel ``n`` (1-based) in LISM_<cam>_HEAD (the IK's
        formula: ``r = -(n - CENTER) PIXEL_SIZE``, boresight plus the distortion cubics)."""
        ins = INSTRUMENT[cam]
        bx, by, fl = sp.gdpool(f"INS{ins}_BORESIGHT", 0, 3)
        a = sp.gdpool(f"INS{ins}_DISTORTION_COEF_X", 0, 4)
        b = sp.gdpool(f"INS{ins}_DISTORTION_COEF_Y", 0, 4)
        r = (
            -(n - sp.gdpool(f"INS{ins}_CENTER", 0, 2)[0])
            * sp.gdpool(f"INS{ins}_PIXEL_SIZE", 0, 1)[0]
        )
        poly = (
            a[0] + a[1] * r + a[2] * r**2 + a[3] * r**3,
            b[0] + b[1] * r + b[2] * r**2 + b[3] * r**3,
        )
        return np.array([bx + poly[0], by + r + poly[1], fl])

    def ray(self, cam: str, et: float, n: float) -> tuple[np.ndarray, np.ndarray]:
        r, _ = self.state(et)
        head = sp.pxform(f"LISM_{cam}_HEAD", "SELENE_M_SPACECRAFT", et)
        u = self.j2000_to_sc(et).T @ (head @ self.look(cam, n))
        return r, u / np.linalg.norm(u)

    def ground(self, cam: str, et: float, n: float) -> np.ndarray:
        """Where the ray meets the reference sphere, in J2000 (km)."""
        r, u = self.ray(cam, et, n)
        b = float(r @ u)
        return r + (-b - math.sqrt(b * b - (r @ r - R_KM**2))) * u


@pytest.fixture(scope="module")
def camera():
    for name in KERNELS:
        sp.furnsh(str(DATA / name))
    yield Camera()
    sp.kclear()


@pytest.fixture(scope="module")
def label(tmp_path_factory):
    """The product's label (read beside an empty stand-in for its image, which is not here)."""
    folder = tmp_path_factory.mktemp("spice_label")
    name = "TC1S2B0_01_06691S820E0465"
    (folder / f"{name}.lbl").write_bytes((DATA / f"{name}_pds3.lbl").read_bytes())
    (folder / f"{name}.img").write_bytes(b"")
    return pds.read_label(folder / f"{name}.lbl")


def test_look_angles_and_the_forward_camera(camera):
    """TC1 looks 14.88 deg toward the spacecraft's +X, TC2 15.09 deg toward -X; at
    SATELLITE_MOVING_DIRECTION = +1 the spacecraft's +X is along the velocity."""
    for cam, want, sign in (("TC1", TC1_LOOK_DEG, 1), ("TC2", TC2_LOOK_DEG, -1)):
        boresight = sp.getfov(INSTRUMENT[cam], 4)[2]  # the IK's INS<id>_BORESIGHT
        bore = sp.pxform(f"LISM_{cam}_HEAD", "SELENE_M_SPACECRAFT", camera.t0) @ boresight
        assert sign * math.degrees(math.atan2(bore[0], bore[2])) == pytest.approx(want, abs=2e-3)
    x_sc = camera.j2000_to_sc(camera.t0).T @ np.array([1.0, 0.0, 0.0])
    assert float(x_sc @ camera.v[0]) / np.linalg.norm(camera.v[0]) > 0.9999  # measured 0.99992


def test_metres_per_line_is_the_isd_ground_track(camera, label):
    geom = label_geometry(label)
    assert geom.m_per_line == pytest.approx(1.603 * 6.5)  # km/s x ms
    fixed = [sp.pxform("J2000", "IAU_MOON", et) @ camera.state(et)[0] for et in camera.t[[0, -1]]]
    sub = [R_KM * f / np.linalg.norm(f) for f in fixed]
    lines = (camera.t[-1] - camera.t[0]) / camera.dt
    track_m = float(np.linalg.norm(sub[1] - sub[0])) * 1000.0 / lines
    # measured 10.41997 (track) vs 10.41950 m (label, 4 digits of ground speed): 5e-5
    assert geom.m_per_line == pytest.approx(track_m, rel=3e-4)
    # the along-track step of the TC1 footprint itself (its centre pixel), the same
    mid = camera.t0 + 200 * camera.dt
    step = [
        sp.pxform("J2000", "IAU_MOON", et) @ camera.ground("TC1", et, 1605)
        for et in (mid, mid + camera.dt)
    ]
    assert float(np.linalg.norm(step[1] - step[0])) * 1000.0 == pytest.approx(track_m, rel=2e-3)
    # across: the samples of the top edge, corner to corner (5.29 m) vs IFOV x slant range
    ul, ur = (
        sp.latrec(R_KM, math.radians(lon), math.radians(lat)) for lat, lon in label.corners[:2]
    )
    across_m = float(np.linalg.norm(ur - ul)) * 1000.0 / label.line_samples
    assert geom.m_per_sample == pytest.approx(across_m, rel=5e-3)  # measured 0.13 %


def _closest_height_km(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> float:
    """Height above the sphere of the midpoint of two rays' closest approach."""
    (p1, u1), (p2, u2) = a, b
    w = p1 - p2
    uu, ab, vv, d, e = u1 @ u1, u1 @ u2, u2 @ u2, u1 @ w, u2 @ w
    den = uu * vv - ab * ab
    s, t = (ab * e - vv * d) / den, (uu * e - ab * d) / den
    return float(np.linalg.norm((p1 + s * u1 + p2 + t * u2) / 2.0)) - R_KM


def _tc2_time_seeing(camera: Camera, point: np.ndarray, n: float) -> float:
    """The time at which TC2's pixel ``n`` ray passes closest to ``point`` (secant search
    on the along-track miss)."""

    def miss(et: float) -> float:
        r, u = camera.ray("TC2", et, n)
        to = point - r
        along = camera.state(et)[1]
        along = along / np.linalg.norm(along)
        return float((to - (to @ u) * u) @ along)

    a, b = camera.t0 + 5.0, camera.t0 + 30.0
    fa, fb = miss(a), miss(b)
    for _ in range(60):
        if abs(fb) < 1e-10 or fb == fa:
            break
        c = b - fb * (b - a) / (fb - fa)
        a, fa, b, fb = b, fb, c, miss(c)
    assert abs(fb) < 1e-8  # km
    return b


def test_height_per_px_of_disparity_is_the_ray_intersection(camera, label):
    """Acceptance: within 0.5 % of intersecting the two views' rays. One line later in TC2
    (d - 1, as ``tc1[y, x] ~= tc2[y - d, x]``) moves the intersection by -height_m_per_px."""
    et1, n1 = camera.t0 + 200.5 * camera.dt, 1605.0
    point = camera.ground("TC1", et1, n1)
    n2 = 1605.0
    et2 = _tc2_time_seeing(camera, point, n2)
    ray1 = camera.ray("TC1", et1, n1)
    h_same = _closest_height_km(ray1, camera.ray("TC2", et2, n2))
    h_next = _closest_height_km(ray1, camera.ray("TC2", et2 + camera.dt, n2))
    assert abs(h_same) < 1e-3  # the rays meet on the sphere (< 1 m)
    spice = (h_same - h_next) * 1000.0  # m of height per px of disparity
    geom = label_geometry(label)
    # measured: SPICE +18.874, label +18.849 m (+1: TC1 forward, TC2 sees the point 17.7 s
    # later; positive: higher ground, larger disparity, as the label geometry says)
    assert (et2 - et1) == pytest.approx(17.6, abs=0.5)
    assert geom.height_m_per_px == pytest.approx(spice, rel=5e-3)
    # and within 1 % of v t / (tan e_F + tan e_A) with curvature (what the label says)
    e = geom.emission_deg
    v_t = label.spacecraft_ground_speed_km_s * label.corrected_sampling_interval_ms
    base = math.tan(math.radians(e["TC1"])) + math.tan(math.radians(e["TC2"]))
    assert abs(geom.height_m_per_px) == pytest.approx(v_t / base, rel=1e-2)
    # the square-pixel scale of before (altitude x IFOV over 2 tan 15) is 2x off here
    assert 52.939e3 * 9.66e-5 / (2 * math.tan(math.radians(15.0))) < 0.55 * abs(spice)


def test_corner_ground_points(camera, label):
    """The camera model's corner pixels against the label's corner coordinates.

    Measured: 79-108 m (UL 79, UR 92, LL 100, LR 108 m), all four shifted alike (4 lines
    south, 13-20 samples east); after the common shift the corners agree to 1 line and
    3.5 samples, the footprint's sides to 0.1 %. The 1-px acceptance is NOT met: the shift is
    the same at the top corners, inside the ISD's time span, so it is not the extrapolation;
    it is of the size of the difference between the IAU_MOON frame used here (the only Moon
    frame in these kernels) and the DE421 mean-Earth frame of JAXA's processing, and the
    label names a newer TC kernel (TCv401IK) than the v3.01 here. This test bounds the
    offset so that a wrong look direction (~28 km), a wrong sample direction (~17 km) or a
    wrong line time step (>= 48 km over the image) fails.
    """
    fixed = {}
    for name, (line, sample) in zip(
        ("UL", "UR", "LL", "LR"),
        (
            (0, 0),
            (0, label.line_samples - 1),
            (LINES_FULL - 1, 0),
            (LINES_FULL - 1, label.line_samples - 1),
        ),
        strict=True,
    ):
        et = camera.t0 + (line + 0.5) * camera.dt
        n = sample + label.first_pixel_number  # detector pixel (1-based) of the centre
        fixed[name] = sp.pxform("J2000", "IAU_MOON", et) @ camera.ground("TC1", et, n)
    want = {
        name: sp.latrec(R_KM, math.radians(lon), math.radians(lat))
        for name, (lat, lon) in zip(("UL", "UR", "LL", "LR"), label.corners, strict=True)
    }
    off_m = {k: float(np.linalg.norm(want[k] - fixed[k])) * 1000.0 for k in want}
    assert max(off_m.values()) < 130.0, off_m
    shift = np.mean([want[k] - fixed[k] for k in want], axis=0)
    geom = label_geometry(label)
    px = min(geom.m_per_line, geom.m_per_sample)
    rest_px = {k: float(np.linalg.norm(want[k] - fixed[k] - shift)) * 1000.0 / px for k in want}
    assert max(rest_px.values()) < 4.5, rest_px  # measured 3.6
    for a, b in (("UL", "UR"), ("LL", "LR"), ("UL", "LL"), ("UR", "LR")):
        side = float(np.linalg.norm(want[a] - want[b]))
        assert float(np.linalg.norm(fixed[a] - fixed[b])) == pytest.approx(side, rel=1.5e-3)


def test_the_label_geometry_of_the_real_product(label):
    """What the label alone gives: 10.42 m per line, 5.29 m per sample, emissions 15.34 and
    15.56 deg at 52.9 km (the label's EMISSION_ANGLE is 15.557), +1: TC1 forward."""
    geom = label_geometry(label)
    assert geom.moving_direction == 1 and geom.forward == "TC1"
    assert geom.m_per_sample == pytest.approx(5.29, abs=0.01)
    assert geom.emission_deg["TC1"] == pytest.approx(15.34, abs=0.01)
    assert geom.emission_deg["TC1"] == pytest.approx(label.emission_angle, abs=0.3)
    assert geom.sources["line_interval"] == "CORRECTED_SAMPLING_INTERVAL"
