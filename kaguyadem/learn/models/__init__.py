"""Residual models: registry of the methods that predict r = d_c - d_u.

``METHODS`` lists every method name (the registry is :mod:`kaguyadem.methods`). Non-learned methods (``"none"``, ``"lpf"``) are plain
functions :func:`predict_residual_px`; learned ones are :class:`ResidualModel` subclasses built
with :func:`build_model` (their modules are imported lazily, so the package imports even when
optional model files are missing).
"""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np

from ...errors import ConfigError
from ...methods import METHODS, NON_LEARNED, REGISTRY
from .base import ResidualModel
from .lpf import lpf_residual, none_residual

#: Learned method -> (module, class name), imported on first use (from :mod:`kaguyadem.methods`).
LEARNED: dict[str, tuple[str, str]] = {
    m.name: (m.module, m.class_name)
    for m in REGISTRY.values()
    if m.learned  # type: ignore[misc]
}


def model_class(method: str) -> type[ResidualModel]:
    """The :class:`ResidualModel` subclass of a learned method (imported lazily)."""
    if method not in LEARNED:
        known = ", ".join(METHODS)
        raise ConfigError(f"unknown learned method {method!r} (methods: {known})")
    module_name, class_name = LEARNED[method]
    module = importlib.import_module(module_name)
    return getattr(module, class_name)


def build_model(method: str, config: dict[str, Any] | None = None) -> ResidualModel:
    """Instantiate a learned method from its JSON-serialisable constructor config."""
    return model_class(method)(**(config or {}))


def dequant_residual(disp_c: np.ndarray, disp_dq: np.ndarray) -> np.ndarray:
    """``dequant``'s residual ``d_c - d_dq`` (px): the compressed disparity minus that of the
    dequantized, rematched pair (float32, NaN where either is invalid)."""
    d = np.asarray(disp_c, dtype=np.float32)
    dq = np.asarray(disp_dq, dtype=np.float32)
    if d.shape != dq.shape:
        raise ConfigError(f"dequant: disp_dq {dq.shape} does not match disp_c {d.shape}")
    return (d - dq).astype(np.float32)


def predict_residual_px(method: str, disp_c: np.ndarray, **kw: Any) -> np.ndarray:
    """Residual (px) of a non-learned method: ``"none"``, ``"lpf"`` (``sigma``) or
    ``"dequant"`` (``disp_dq``: the rematched disparity of the dequantized pair)."""
    if method == "none":
        return none_residual(disp_c)
    if method == "lpf":
        return lpf_residual(disp_c, **kw)
    if method == "dequant":
        if kw.get("disp_dq") is None:
            raise ConfigError("dequant needs disp_dq (the dequant rule's disparity) in the tiles")
        return dequant_residual(disp_c, kw["disp_dq"])
    raise ConfigError(f"{method!r} is not a non-learned method (use {', '.join(NON_LEARNED)})")


__all__ = [
    "LEARNED",
    "METHODS",
    "NON_LEARNED",
    "ResidualModel",
    "build_model",
    "dequant_residual",
    "lpf_residual",
    "model_class",
    "none_residual",
    "predict_residual_px",
]
