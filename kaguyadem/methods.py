"""The one registry of residual methods: names, learned or not, which take the table.

Torch-free, so the workflow (config checks, wildcards), the CLI and the models all import it
without loading a network library. ``kaguyadem.learn.models`` maps the learned names to their
classes; ``config/schema.yaml``'s method enums are checked against :data:`METHODS` by the
test suite.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import ConfigError, KaguyaDemError


@dataclass(frozen=True)
class Method:
    """One way of predicting the residual ``r = d_c - d_u`` of a compressed pair.

    Attributes
    ----------
    name : registry name (config ``methods``, result folders, report rows).
    learned : needs a ``train`` job and a model folder.
    uses_table : the prediction depends on the quantization table of the pair, so one model
        (or no model) serves every table of the registry.
    module, class_name : where a learned method's :class:`~kaguyadem.learn.models.base.ResidualModel`
        subclass lives (imported on first use).
    summary : one line for the README and the report.
    """

    name: str
    learned: bool
    uses_table: bool
    module: str | None = None
    class_name: str | None = None
    summary: str = ""


_ALL: tuple[Method, ...] = (
    Method("none", False, False, summary="no correction (the compressed disparity as is)"),
    Method("lpf", False, False, summary="low-pass filter of d_c: the paper's LPF baseline"),
    Method(
        "dequant",
        False,
        True,
        summary="training-free: both images dequantized in their own 8x8 grids, rematched "
        "(r = d_c - d_dq)",
    ),
    Method(
        "unet",
        True,
        False,
        "kaguyadem.learn.models.unet",
        "ResidualUNet",
        "U-Net on the rectified compressed pair (one model per table set)",
    ),
    Method(
        "unet_tablecond",
        True,
        True,
        "kaguyadem.learn.models.unet",
        "TableCondUNet",
        "U-Net conditioned on the quantization table (one model for all tables)",
    ),
    Method(
        "diffusion",
        True,
        False,
        "kaguyadem.learn.models.diffusion",
        "DiffusionResidual",
        "Palette-style conditional diffusion model (the paper's method)",
    ),
    Method(
        "stereonet",
        True,
        False,
        "kaguyadem.learn.models.stereonet",
        "StereoNetResidual",
        "recurrent stereo refinement of d_c (IGEV++-like baseline)",
    ),
)

#: name -> :class:`Method`, in report order.
REGISTRY: dict[str, Method] = {m.name: m for m in _ALL}
#: All method names, in report order.
METHODS: tuple[str, ...] = tuple(REGISTRY)
#: Methods that need a ``train`` job.
LEARNED: tuple[str, ...] = tuple(m.name for m in _ALL if m.learned)
#: Methods without training.
NON_LEARNED: tuple[str, ...] = tuple(m.name for m in _ALL if not m.learned)
#: Non-learned methods and the extra tile planes / scene rasters they read besides ``disp_c``.
INPUTS: dict[str, tuple[str, ...]] = {"none": (), "lpf": (), "dequant": ("disp_dq",)}


def applied_residual(residual_px: np.ndarray) -> np.ndarray:
    """The correction as it is applied, ``d_c - applied_residual(r_hat)``: a NaN (a method
    without an answer there, e.g. ``dequant`` where the rematch of the dequantized pair found
    no match) is no correction, so the pixel keeps ``d_c`` instead of becoming a hole. The DEM
    stages apply it so and the evaluation scores it so."""
    r_hat = np.asarray(residual_px)
    return np.where(np.isfinite(r_hat), r_hat, 0.0).astype(r_hat.dtype, copy=False)


def method(name: str) -> Method:
    """The registry entry of ``name`` (:class:`ConfigError` listing the known names)."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise ConfigError(f"unknown method {name!r} (methods: {', '.join(METHODS)})") from None


def check_model_table(
    meta: Mapping[str, Any], table: str, model_dir: str, force: bool = False
) -> None:
    """Refuse a model trained for other tables than ``table`` (unless ``force``).

    A table-conditioned method serves any table of the registry; any other learned model
    serves only the tables it was trained on (``model.json``'s ``tables``).
    """
    entry = method(str(meta["method"]))
    if entry.uses_table:
        return
    trained = list(meta.get("tables") or [])
    if trained and table not in trained and not force:
        raise KaguyaDemError(
            f"model {entry.name} was trained for table(s) {', '.join(trained)}, not {table}; "
            "use a table-conditioned model (unet_tablecond) or force",
            model_dir,
        )
