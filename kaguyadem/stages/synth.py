"""Stage of ``synth.smk``: generate one synthetic scene of the catalog."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..scene import catalog


def synthesize_stage(
    scene_json: str | os.PathLike,
    *,
    seed: int,
    index: int,
    n_scenes: int,
    shape: Sequence[int],
    scene_kwargs: Mapping[str, Any] | None = None,
    low_orbit_scenes: Sequence[int] = (),
) -> dict[str, Any]:
    """Generate synthetic scene ``index`` of a catalog of ``n_scenes`` into its folder
    (the folder of ``scene_json``: TC1/TC2 products, truth DEM and disparity, scene.json);
    a low-orbit scene (:data:`kaguyadem.scene.synth.LOW_ORBIT`) when ``index`` is in
    ``low_orbit_scenes``."""

    out_dir = Path(scene_json).parent
    return catalog.synthesize_scene(
        out_dir,
        seed=seed,
        index=index,
        n_scenes=n_scenes,
        shape=tuple(shape),
        low_orbit=int(index) in {int(i) for i in low_orbit_scenes},
        **dict(scene_kwargs or {}),
    )
