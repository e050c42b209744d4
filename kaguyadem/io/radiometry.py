"""The radiometric chain a TC label describes: exposure, calibration files, DN per raw count.

TC's onboard coder saw raw 10-bit counts; the ground calibrated them after decompression
(``docs/pds.md``, "The onboard chain"). A Level-2B0 label names that calibration:
``EXPOSURE_MODE_ID`` (LONG / MIDDLE / SHORT) and ``LINE_EXPOSURE_DURATION`` (6.5 / 3.25 /
1.625 ms) at the top level, and in ``OBJECT = PROCESSING_PARAMETERS`` the dark, flat,
efficiency and nonlinearity files, ``RAD_CNV_COEF`` (counts per ms per radiance unit) and
the saturation thresholds. :class:`Radiometry` holds them (the neighbour of
:class:`kaguyadem.dem.geometry.StereoGeometry`) and gives the nominal DN per raw count,
``1 / (SCALING_FACTOR * RAD_CNV_COEF * t_ms)``: about 3.12 (LONG), 6.25 (MIDDLE) and
12.5 (SHORT) for TC1. That reading of ``RAD_CNV_COEF`` is an inference from the labels
(``docs/onboard.md`` gives the evidence), not a documented formula.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..errors import LabelError

#: LINE_EXPOSURE_DURATION (ms) of each EXPOSURE_MODE_ID.
EXPOSURE_MS: dict[str, float] = {"LONG": 6.5, "MIDDLE": 3.25, "SHORT": 1.625}
#: RAD_CNV_COEF the synthetic labels carry: TC1 as the real label TC1S2B0_01_06691S820E0465; TC2
#: as issue 40 reports for a real TC2 label (not in the repository to check). Products are always
#: read with their own label's value.
RAD_CNV_COEF: dict[str, float] = {"TC1": 3.790009, "TC2": 3.723389}
#: The L2A (raw count) saturation threshold of the real labels.
L2A_SATURATION_THRESHOLD: int = 1023
#: The labels' calibration file keywords (PROCESSING_PARAMETERS).
FILE_KEYWORDS: tuple[str, ...] = (
    "DARK_FILE_NAME",
    "FLAT_FILE_NAME",
    "EFFIC_FILE_NAME",
    "NONLIN_FILE_NAME",
)


@dataclass(frozen=True)
class Radiometry:
    """The radiometric keywords of one TC label (see the module docstring).

    ``exposure_ms`` is ``LINE_EXPOSURE_DURATION``, ``rad_cnv_coef`` is ``RAD_CNV_COEF``,
    ``scaling_factor`` the IMAGE's ``SCALING_FACTOR``; ``files`` maps the
    :data:`FILE_KEYWORDS` present to their file names.
    """

    instrument_id: str
    exposure_mode: str | None
    exposure_ms: float | None
    rad_cnv_coef: float | None
    scaling_factor: float
    files: dict[str, str] = field(default_factory=dict)
    l2a_saturation_threshold: int | None = None
    dark_valid_minimum: float | None = None
    radiance_saturation_threshold: float | None = None

    @property
    def known(self) -> bool:
        """True when the label gives what :attr:`dn_per_count` needs."""
        return bool(self.exposure_ms and self.rad_cnv_coef and self.scaling_factor > 0)

    @property
    def dn_per_count(self) -> float:
        """Nominal stored DN per raw count, ``1 / (SCALING_FACTOR * RAD_CNV_COEF * t_ms)``
        (before the flat field; LabelError when the label lacks a term)."""
        if not self.known:
            raise LabelError(
                "label lacks LINE_EXPOSURE_DURATION, RAD_CNV_COEF or SCALING_FACTOR "
                "(the onboard chain needs them)"
            )
        return 1.0 / (self.scaling_factor * float(self.rad_cnv_coef) * float(self.exposure_ms))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        out = dict(self.__dict__)
        out["dn_per_count"] = self.dn_per_count if self.known else None
        return out


def _number(value: Any) -> float | None:
    if isinstance(value, list) and len(value) == 1:
        value = value[0]
    try:
        out = float(value)
    except (TypeError, ValueError):
        return None
    return out if out == out else None


def radiometry_of(label: Any) -> Radiometry:
    """:class:`Radiometry` from a :class:`~kaguyadem.io.pds.TCLabel` (its ``extra`` holds the
    keywords; missing ones are None). The exposure falls back on the mode's nominal duration."""
    extra = dict(getattr(label, "extra", {}) or {})
    mode = extra.get("EXPOSURE_MODE_ID")
    mode = str(mode).strip().upper() if mode not in (None, "", "N/A") else None
    t_ms = _number(extra.get("LINE_EXPOSURE_DURATION"))
    if t_ms is None and mode in EXPOSURE_MS:
        t_ms = EXPOSURE_MS[mode]
    files = {k: str(extra[k]) for k in FILE_KEYWORDS if extra.get(k) not in (None, "", "N/A")}
    sat = _number(extra.get("L2A_SATURATION_THRESHOLD"))
    return Radiometry(
        instrument_id=str(getattr(label, "instrument_id", "")),
        exposure_mode=mode,
        exposure_ms=t_ms,
        rad_cnv_coef=_number(extra.get("RAD_CNV_COEF")),
        scaling_factor=float(getattr(label, "scaling_factor", 0.0) or 0.0),
        files=files,
        l2a_saturation_threshold=None if sat is None else int(sat),
        dark_valid_minimum=_number(extra.get("DARK_VALID_MINIMUM")),
        radiance_saturation_threshold=_number(extra.get("RADIANCE_SATURATION_THRESHOLD")),
    )


def calibration_file_names(
    instrument_id: str, exposure_mode: str, revolution: int, compressed: bool = False
) -> dict[str, str]:
    """Calibration file names in the real labels' pattern (e.g. ``TC1_DRK_04740_07536_L_N_b05.csv``):
    the revolution range, the exposure's initial, ``C`` / ``N`` for compressed or not."""
    r0 = max(0, int(revolution) // 1000 * 1000)
    span = f"{r0:05d}_{r0 + 999:05d}"
    m = exposure_mode[0].upper()
    c = "C" if compressed else "N"
    return {
        "DARK_FILE_NAME": f"{instrument_id}_DRK_{span}_{m}_{c}_b05.csv",
        "FLAT_FILE_NAME": f"{instrument_id}_FLT_{span}_N_{c}_b05.csv",
        "EFFIC_FILE_NAME": f"{instrument_id}_EFF_PRFLT_N_{c}_v01.csv",
        "NONLIN_FILE_NAME": f"{instrument_id}_NLT_PRFLT_N_{c}_v01.csv",
    }


def radiometry_keywords(
    instrument_id: str, exposure_mode: str, revolution: int, compressed: bool = False
) -> tuple[dict[str, Any], dict[str, str], dict[str, str]]:
    """The label keywords of a synthetic product's chain: ``(extra, units, objects)`` for
    :class:`~kaguyadem.io.pds.TCLabel` (top-level exposure; the rest in
    PROCESSING_PARAMETERS, as the real labels)."""
    extra: dict[str, Any] = {
        "EXPOSURE_MODE_ID": exposure_mode,
        "LINE_EXPOSURE_DURATION": EXPOSURE_MS[exposure_mode],
        **calibration_file_names(instrument_id, exposure_mode, revolution, compressed),
        "RAD_CNV_COEF": RAD_CNV_COEF[instrument_id],
        "L2A_SATURATION_THRESHOLD": L2A_SATURATION_THRESHOLD,
        "DARK_VALID_MINIMUM": -5,
        "RADIANCE_SATURATION_THRESHOLD": 425.971,
    }
    units = {
        "LINE_EXPOSURE_DURATION": "ms",
        "RAD_CNV_COEF": "W/m**2/micron/sr",
        "RADIANCE_SATURATION_THRESHOLD": "W/m**2/micron/sr",
    }
    objects = {
        k: "PROCESSING_PARAMETERS"
        for k in extra
        if k not in ("EXPOSURE_MODE_ID", "LINE_EXPOSURE_DURATION")
    }
    return extra, units, objects
