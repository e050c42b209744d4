"""benchmarks/shift_real.py: paper Table II on real lunar images, and its Markdown page."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
from conftest import ROOT, load_benchmark, subprocess_env


def test_paper_dn_brings_the_mean_to_the_papers_and_floors_shadows_at_zero():
    mod = load_benchmark("shift_real")
    v = np.array([[-5.0, 0.0, 10.0, 30.0]], np.float32)
    out = mod.paper_dn(v)
    assert out[0, 0] == 0.0 and out.dtype == np.float32
    assert abs(float(np.mean(mod.paper_dn(np.array([[1.0, 3.0]])))) - 1552) < 1


def test_shift_real_writes_the_table_with_the_papers_beside_it(tmp_path: Path):
    md = tmp_path / "real.md"
    image = ROOT / "tests" / "data" / "lunar" / "as15_m_0297_shadow.png"
    cmd = [sys.executable, str(ROOT / "benchmarks" / "shift_real.py"), "--images", str(image)]
    cmd += ["--scales", "1", "0.05", "--markdown", str(md)]
    out = subprocess.run(cmd, capture_output=True, text=True, env=subprocess_env(), check=True)
    assert "as15_m_0297_shadow.png" in out.stdout
    page = md.read_text()
    assert page.startswith("# Table II on real lunar images")
    assert "\n| 1 | " in page and "| 0.017 |" in page and "| 0.095 |" in page
