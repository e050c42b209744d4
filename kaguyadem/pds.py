"""Read and write Kaguya Terrain Camera PDS3 products (labels and 16-bit images).

Two label dialects occur in the wild and both are read (with the PDS community's ``pvl``
parser, which handles both):

* JAXA product-search style: quoted strings, ``/* comments */``, ``OBJECT = IMAGE ...
  END_OBJECT = IMAGE``, ``ENCODING_TYPE`` inside IMAGE, attached labels with
  ``^IMAGE = 7609 <BYTES>`` (1-based byte offset into the same file), brace sets.
* Archive style: unquoted values, ``Object = IMAGE ... End_Object``, ``COMPRESSION_TYPE``
  inside IMAGE, detached ``^IMAGE = (NAME.img, 1 <BYTES>)``, one-element lists with units.

Images may be attached or detached, and detached images may be gzipped (``.img.gz``).
Pixel values are returned as float32 DN = raw * SCALING_FACTOR + OFFSET, with the label's
INVALID_VALUE codes mapped to NaN.
"""

from __future__ import annotations

import datetime as _dt
import gzip
import os
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import atomic
from .errors import ImageError, LabelError

#: Invalid-value codes written by default (L2B0 convention).
DEFAULT_INVALID_VALUES: tuple[float, ...] = (-20000.0, -21000.0, -22000.0, -23000.0)

_SAMPLE_DTYPES: dict[tuple[str, int], str] = {
    ("MSB_INTEGER", 16): ">i2",
    ("LSB_INTEGER", 16): "<i2",
    ("MSB_UNSIGNED_INTEGER", 16): ">u2",
    ("LSB_UNSIGNED_INTEGER", 16): "<u2",
    ("UNSIGNED_INTEGER", 16): ">u2",
    ("INTEGER", 16): ">i2",
    ("MSB_INTEGER", 32): ">i4",
    ("LSB_INTEGER", 32): "<i4",
    ("MSB_UNSIGNED_INTEGER", 8): "u1",
    ("LSB_UNSIGNED_INTEGER", 8): "u1",
    ("UNSIGNED_INTEGER", 8): "u1",
    ("MSB_INTEGER", 8): "i1",
    ("IEEE_REAL", 32): ">f4",
    ("PC_REAL", 32): "<f4",
}

_CORNER_KEYS = ("UPPER_LEFT", "UPPER_RIGHT", "LOWER_LEFT", "LOWER_RIGHT")


@dataclass
class TCLabel:
    """The keywords of a TC Level-2B0 PDS3 label that kaguya-dem uses.

    Angles are in degrees, altitude in km, ``corners`` are ``(lat, lon)`` in degrees in the
    order upper-left, upper-right, lower-left, lower-right (image line 0 is "upper").
    ``q_table_id`` is ``None`` for uncompressed products (``Q_TABLE_ID = N/A``).
    ``satellite_moving_direction`` is +1 when TC1 looks forward along the ground track and
    -1 when TC2 does.
    """

    product_id: str
    instrument_id: str  # "TC1" or "TC2"
    lines: int
    line_samples: int
    sample_type: str = "MSB_INTEGER"
    sample_bits: int = 16
    scaling_factor: float = 1.0
    offset: float = 0.0
    invalid_values: tuple[float, ...] = DEFAULT_INVALID_VALUES
    revolution_number: int | None = None
    swath_mode_id: str | None = None
    first_pixel_number: int | None = None
    q_table_id: str | None = None
    huffman_table_id: str | None = None
    compression_type: str = "N/A"
    data_compression_percent_mean: float | None = None
    corners: list[tuple[float, float]] = field(default_factory=list)
    scene_center_latitude: float | None = None
    scene_center_longitude: float | None = None
    incidence_angle: float | None = None
    emission_angle: float | None = None
    phase_angle: float | None = None
    solar_azimuth_angle: float | None = None
    spacecraft_altitude_km: float | None = None
    illumination_condition: str | None = None
    corrected_start_time: str | None = None
    scene_average_dn: float | None = None
    scene_stdev_dn: float | None = None
    satellite_moving_direction: int = 1
    path: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def compressed(self) -> bool:
        """True when the product was DCT-compressed onboard (``Q_TABLE_ID`` not ``N/A``)."""
        return self.q_table_id is not None

    @property
    def stereo_mode(self) -> bool:
        """True for stereo-mode (``W``) products, judged from the product id."""
        return len(self.product_id) > 3 and self.product_id[3].upper() == "W"

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape ``(lines, line_samples)``."""
        return (self.lines, self.line_samples)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict of all fields (plus ``compressed``)."""
        out = asdict(self)
        out["corners"] = [list(c) for c in self.corners]
        out["invalid_values"] = list(self.invalid_values)
        out["compressed"] = self.compressed
        return out


# --------------------------------------------------------------------------------------
# label parsing
# --------------------------------------------------------------------------------------
_END_RE = re.compile(rb"(?mi)^[ \t]*END[ \t]*\r?$")


def _label_text_from_bytes(raw: bytes, path: Path) -> str:
    """Cut the label off the head of an attached-label file (up to the END statement)."""
    match = _END_RE.search(raw)
    if match is None:
        raise LabelError("no END statement: label is truncated or not a PDS3 label", path)
    try:
        return raw[: match.end()].decode("latin-1")
    except UnicodeDecodeError as exc:  # pragma: no cover - latin-1 decodes any byte
        raise LabelError(f"label is not text ({exc})", path) from exc


def _open_bytes(path: Path, limit: int | None = None) -> bytes:
    opener = gzip.open if path.suffix.lower() == ".gz" else open
    try:
        with opener(path, "rb") as fh:
            return fh.read() if limit is None else fh.read(limit)
    except FileNotFoundError as exc:
        raise LabelError("file not found", path) from exc
    except (OSError, EOFError) as exc:
        raise ImageError(f"cannot read file ({exc})", path) from exc


def _looks_like_label(head: bytes) -> bool:
    text = head.lstrip()[:64].upper()
    return text.startswith(b"PDS_VERSION_ID") or text.startswith(b"CCSD") or b"PDS3" in text


def _parse_pvl(text: str, path: Path) -> Any:
    import pvl

    try:
        return pvl.loads(text)
    except Exception as exc:  # pvl raises several exception types
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise LabelError(f"garbled label: {msg}", path) from exc


def _plain(value: Any) -> Any:
    """Strip pvl units and one-element lists; turn dates into ISO strings."""
    if hasattr(value, "value") and hasattr(value, "units"):
        value = value.value
    if isinstance(value, (list, tuple)) and len(value) == 1:
        return _plain(value[0])
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (set, frozenset)):
        return sorted(_plain(v) for v in value)
    if isinstance(value, (_dt.datetime, _dt.date, _dt.time)):
        return value.isoformat().replace("+00:00", "")
    return value


def _flatten(module: Any) -> dict[str, Any]:
    """Top-level keywords, then those of nested objects/groups (IMAGE wins for its keys)."""
    flat: dict[str, Any] = {}
    nested: list[tuple[str, Any]] = []
    for key, value in module.items():
        if hasattr(value, "items") and not isinstance(value, (str, bytes)):
            nested.append((str(key).upper(), value))
        else:
            flat.setdefault(str(key).upper(), value)
    for name, obj in nested:
        for key, value in _flatten(obj).items():
            key = key.upper()
            if name == "IMAGE" or key not in flat:
                flat[key] = value
    return flat


def _na(value: Any) -> bool:
    return value is None or (
        isinstance(value, str) and value.strip().upper() in {"N/A", "NULL", "UNK", "NONE", ""}
    )


def _as_float(value: Any, key: str, path: Path) -> float | None:
    value = _plain(value)
    if _na(value):
        return None
    try:
        return float(value)
    except (TypeError, ValueError) as exc:
        raise LabelError(f"{key} is not a number: {value!r}", path) from exc


def _as_int(value: Any, key: str, path: Path) -> int | None:
    number = _as_float(value, key, path)
    return None if number is None else int(round(number))


def _as_str(value: Any) -> str | None:
    value = _plain(value)
    if _na(value):
        return None
    if isinstance(value, list):
        return ",".join(str(v) for v in value)
    return str(value).strip()


def _label_from_flat(flat: dict[str, Any], path: Path) -> TCLabel:
    def get(key: str) -> Any:
        return flat.get(key)

    for key in ("LINES", "LINE_SAMPLES"):
        if key not in flat:
            raise LabelError(f"label has no {key}", path)
    lines = _as_int(get("LINES"), "LINES", path)
    samples = _as_int(get("LINE_SAMPLES"), "LINE_SAMPLES", path)
    if not lines or not samples or lines < 1 or samples < 1:
        raise LabelError(f"bad image size LINES={lines} LINE_SAMPLES={samples}", path)

    sample_type = (_as_str(get("SAMPLE_TYPE")) or "MSB_INTEGER").upper()
    sample_bits = _as_int(get("SAMPLE_BITS"), "SAMPLE_BITS", path) or 16
    if (sample_type, sample_bits) not in _SAMPLE_DTYPES:
        raise LabelError(f"unknown SAMPLE_TYPE {sample_type} with SAMPLE_BITS {sample_bits}", path)

    invalid = _plain(get("INVALID_VALUE"))
    if invalid is None or _na(invalid):
        invalid_values: tuple[float, ...] = ()
    else:
        invalid_list = invalid if isinstance(invalid, list) else [invalid]
        invalid_values = tuple(float(_plain(v)) for v in invalid_list if not _na(_plain(v)))

    q_table = _as_str(get("Q_TABLE_ID"))
    compression = _as_str(get("COMPRESSION_TYPE")) or _as_str(get("ENCODING_TYPE")) or "N/A"

    corners: list[tuple[float, float]] = []
    for corner in _CORNER_KEYS:
        lat = _as_float(get(f"{corner}_LATITUDE"), f"{corner}_LATITUDE", path)
        lon = _as_float(get(f"{corner}_LONGITUDE"), f"{corner}_LONGITUDE", path)
        if lat is not None and lon is not None:
            corners.append((lat, lon))
    if len(corners) != 4:
        corners = []

    product_id = _as_str(get("PRODUCT_ID")) or path.stem.split(".")[0]
    instrument = (_as_str(get("INSTRUMENT_ID")) or product_id[:3]).upper()
    moving = _as_int(get("SATELLITE_MOVING_DIRECTION"), "SATELLITE_MOVING_DIRECTION", path)

    known = {
        "PRODUCT_ID",
        "INSTRUMENT_ID",
        "REVOLUTION_NUMBER",
        "LINES",
        "LINE_SAMPLES",
        "SAMPLE_TYPE",
        "SAMPLE_BITS",
        "SCALING_FACTOR",
        "OFFSET",
        "INVALID_VALUE",
        "SWATH_MODE_ID",
        "FIRST_PIXEL_NUMBER",
        "Q_TABLE_ID",
        "HUFFMAN_TABLE_ID",
        "COMPRESSION_TYPE",
        "ENCODING_TYPE",
        "DATA_COMPRESSION_PERCENT_MEAN",
        "SCENE_CENTER_LATITUDE",
        "SCENE_CENTER_LONGITUDE",
        "INCIDENCE_ANGLE",
        "EMISSION_ANGLE",
        "PHASE_ANGLE",
        "SOLAR_AZIMUTH_ANGLE",
        "SPACECRAFT_ALTITUDE",
        "ILLUMINATION_CONDITION",
        "CORRECTED_START_TIME",
        "SCENE_AVERAGE_DN",
        "SCENE_STDEV_DN",
        "SATELLITE_MOVING_DIRECTION",
    } | {f"{c}_{a}" for c in _CORNER_KEYS for a in ("LATITUDE", "LONGITUDE")}
    extra = {k: _plain(v) for k, v in flat.items() if k not in known and not k.startswith("^")}

    return TCLabel(
        product_id=product_id,
        instrument_id=instrument,
        lines=lines,
        line_samples=samples,
        sample_type=sample_type,
        sample_bits=sample_bits,
        scaling_factor=_as_float(get("SCALING_FACTOR"), "SCALING_FACTOR", path) or 1.0,
        offset=_as_float(get("OFFSET"), "OFFSET", path) or 0.0,
        invalid_values=invalid_values,
        revolution_number=_as_int(get("REVOLUTION_NUMBER"), "REVOLUTION_NUMBER", path),
        swath_mode_id=_as_str(get("SWATH_MODE_ID")),
        first_pixel_number=_as_int(get("FIRST_PIXEL_NUMBER"), "FIRST_PIXEL_NUMBER", path),
        q_table_id=q_table,
        huffman_table_id=_as_str(get("HUFFMAN_TABLE_ID")),
        compression_type=compression,
        data_compression_percent_mean=_as_float(
            get("DATA_COMPRESSION_PERCENT_MEAN"), "DATA_COMPRESSION_PERCENT_MEAN", path
        ),
        corners=corners,
        scene_center_latitude=_as_float(
            get("SCENE_CENTER_LATITUDE"), "SCENE_CENTER_LATITUDE", path
        ),
        scene_center_longitude=_as_float(
            get("SCENE_CENTER_LONGITUDE"), "SCENE_CENTER_LONGITUDE", path
        ),
        incidence_angle=_as_float(get("INCIDENCE_ANGLE"), "INCIDENCE_ANGLE", path),
        emission_angle=_as_float(get("EMISSION_ANGLE"), "EMISSION_ANGLE", path),
        phase_angle=_as_float(get("PHASE_ANGLE"), "PHASE_ANGLE", path),
        solar_azimuth_angle=_as_float(get("SOLAR_AZIMUTH_ANGLE"), "SOLAR_AZIMUTH_ANGLE", path),
        spacecraft_altitude_km=_as_float(get("SPACECRAFT_ALTITUDE"), "SPACECRAFT_ALTITUDE", path),
        illumination_condition=_as_str(get("ILLUMINATION_CONDITION")),
        corrected_start_time=_as_str(get("CORRECTED_START_TIME")),
        scene_average_dn=_as_float(get("SCENE_AVERAGE_DN"), "SCENE_AVERAGE_DN", path),
        scene_stdev_dn=_as_float(get("SCENE_STDEV_DN"), "SCENE_STDEV_DN", path),
        satellite_moving_direction=1 if moving is None or moving >= 0 else -1,
        path=str(path),
        extra=extra,
    )


@dataclass
class _Located:
    label: TCLabel
    image_path: Path
    byte_offset: int  # 0-based offset of the first image byte in image_path


def _find_detached_label(image_path: Path) -> Path | None:
    name = image_path.name
    base = name[: -len(".gz")] if name.lower().endswith(".gz") else name
    stem = base.rsplit(".", 1)[0]
    for suffix in (".lbl", ".LBL", ".Lbl"):
        candidate = image_path.with_name(stem + suffix)
        if candidate.exists():
            return candidate
    return None


def _resolve_image_file(label_path: Path, name: str) -> Path:
    folder = label_path.parent
    candidates = [folder / name, folder / name.lower(), folder / name.upper()]
    candidates += [Path(str(c) + ".gz") for c in candidates] + [
        Path(str(c) + ".GZ") for c in candidates
    ]
    for candidate in candidates:
        if candidate.exists():
            return candidate
    raise ImageError(f"image file {name} named by ^IMAGE not found", label_path)


def _locate(path: str | os.PathLike) -> _Located:
    path = Path(path)
    if not path.exists():
        raise LabelError("file not found", path)
    head = _open_bytes(path, 1 << 16)
    if not _looks_like_label(head):
        if path.suffix.lower() == ".lbl":
            raise LabelError("not a PDS3 label (no PDS_VERSION_ID at the start)", path)
        label_path = _find_detached_label(path)
        if label_path is None:
            raise LabelError("no PDS3 label: not attached and no .lbl beside it", path)
        located = _locate(label_path)
        return located

    raw = head
    if _END_RE.search(raw) is None:  # a long attached label: read more
        raw = _open_bytes(path, 1 << 22)
    text = _label_text_from_bytes(raw, path)
    module = _parse_pvl(text, path)
    flat = _flatten(module)
    label = _label_from_flat(flat, path)

    pointer = _plain(module.get("^IMAGE")) if "^IMAGE" in module else flat.get("^IMAGE")
    pointer = _plain(pointer)
    record_bytes = _as_int(flat.get("RECORD_BYTES"), "RECORD_BYTES", path)
    units_bytes = _pointer_in_bytes(module)
    if pointer is None:
        raise LabelError("label has no ^IMAGE pointer", path)
    if isinstance(pointer, list):  # (FILE, offset)
        image_path = _resolve_image_file(path, str(pointer[0]))
        start = int(_plain(pointer[1])) if len(pointer) > 1 else 1
    elif isinstance(pointer, str):
        image_path = _resolve_image_file(path, pointer)
        start = 1
    else:  # integer offset into this file
        image_path = path
        start = int(pointer)
    if units_bytes or record_bytes is None:
        offset = start - 1
    else:
        offset = (start - 1) * record_bytes
    return _Located(label=label, image_path=image_path, byte_offset=offset)


def _pointer_in_bytes(module: Any) -> bool:
    value = module.get("^IMAGE")
    if isinstance(value, (list, tuple)):
        value = value[-1]
    units = getattr(value, "units", None)
    return units is not None and str(units).upper() == "BYTES"


def read_label(path: str | os.PathLike) -> TCLabel:
    """Read the PDS3 label of a TC product.

    ``path`` may be a detached label (``.lbl``), an image with an attached label, or an
    image (``.img`` / ``.img.gz``) with a detached label beside it. Raises
    :class:`~kaguyadem.errors.LabelError` naming the file for a missing or garbled label.
    """
    return _locate(path).label


def read_image(path: str | os.PathLike) -> tuple[np.ndarray, TCLabel]:
    """Read a TC product as float32 DN (invalid pixels NaN) and its label.

    ``path`` may be the label or the image (attached or detached, gzipped or not).
    Raises :class:`~kaguyadem.errors.ImageError` for a truncated image.
    """
    located = _locate(path)
    label = located.label
    dtype = np.dtype(_SAMPLE_DTYPES[(label.sample_type, label.sample_bits)])
    prefix = int(label.extra.get("LINE_PREFIX_BYTES", 0) or 0)
    suffix = int(label.extra.get("LINE_SUFFIX_BYTES", 0) or 0)
    line_bytes = prefix + label.line_samples * dtype.itemsize + suffix
    need = located.byte_offset + label.lines * line_bytes
    raw = _open_bytes(located.image_path)
    if len(raw) < need:
        raise ImageError(
            f"image is truncated: {len(raw)} bytes, label needs {need} "
            f"({label.lines} x {label.line_samples} {label.sample_type} {label.sample_bits}-bit)",
            located.image_path,
        )
    detached = located.image_path != Path(label.path or "")
    if detached and len(raw) != need:
        raise ImageError(
            f"image size does not match its label: {len(raw)} bytes, label says {need} "
            f"({label.lines} x {label.line_samples} {label.sample_type} {label.sample_bits}-bit)",
            located.image_path,
        )
    block = np.frombuffer(
        raw, dtype=np.uint8, count=label.lines * line_bytes, offset=located.byte_offset
    )
    block = block.reshape(label.lines, line_bytes)[
        :, prefix : prefix + label.line_samples * dtype.itemsize
    ]
    counts = np.ascontiguousarray(block).view(dtype).reshape(label.lines, label.line_samples)
    dn = counts.astype(np.float32) * np.float32(label.scaling_factor) + np.float32(label.offset)
    if label.invalid_values:
        dn[np.isin(counts, np.asarray(label.invalid_values, dtype=counts.dtype))] = np.nan
    return dn, label


# --------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------
def _fmt(value: Any) -> str:
    if value is None:
        return "N/A"
    if isinstance(value, bool):
        return "TRUE" if value else "FALSE"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, (list, tuple)):
        return "(" + ", ".join(_fmt(v) for v in value) + ")"
    text = str(value)
    if re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", text) or text == "N/A":
        return text
    if re.fullmatch(r"\d{4}-\d{2}-\d{2}T[\d:.]+Z?", text):
        return text
    return '"' + text.replace('"', "'") + '"'


def format_label(label: TCLabel, image_name: str) -> str:
    """Render ``label`` as a detached PDS3 label pointing at ``image_name``."""

    def line(key: str, value: Any, unit: str | None = None, indent: int = 0) -> str:
        text = _fmt(value)
        if unit and value is not None:
            text = f"{text} <{unit}>"
        return f"{' ' * indent}{key:<32} = {text}"

    out = [
        line("PDS_VERSION_ID", "PDS3"),
        "/* kaguya-dem: TC Level-2B0 product (detached label) */",
        line("RECORD_TYPE", "UNDEFINED"),
        f'{"^IMAGE":<32} = ("{image_name}", 1 <BYTES>)',
        line("PRODUCT_ID", label.product_id),
        line("INSTRUMENT_ID", label.instrument_id),
        line("REVOLUTION_NUMBER", label.revolution_number),
        line("SWATH_MODE_ID", label.swath_mode_id),
        line("FIRST_PIXEL_NUMBER", label.first_pixel_number),
        line("CORRECTED_START_TIME", label.corrected_start_time),
        line("SATELLITE_MOVING_DIRECTION", label.satellite_moving_direction),
        line("SPACECRAFT_ALTITUDE", label.spacecraft_altitude_km, "km"),
        line("ILLUMINATION_CONDITION", label.illumination_condition),
        line("SCENE_CENTER_LATITUDE", label.scene_center_latitude, "deg"),
        line("SCENE_CENTER_LONGITUDE", label.scene_center_longitude, "deg"),
    ]
    for corner, (lat, lon) in zip(_CORNER_KEYS, label.corners, strict=False):
        out.append(line(f"{corner}_LATITUDE", lat, "deg"))
        out.append(line(f"{corner}_LONGITUDE", lon, "deg"))
    out += [
        line("INCIDENCE_ANGLE", label.incidence_angle, "deg"),
        line("EMISSION_ANGLE", label.emission_angle, "deg"),
        line("PHASE_ANGLE", label.phase_angle, "deg"),
        line("SOLAR_AZIMUTH_ANGLE", label.solar_azimuth_angle, "deg"),
        line("SCENE_AVERAGE_DN", label.scene_average_dn),
        line("SCENE_STDEV_DN", label.scene_stdev_dn),
    ]
    for key, value in sorted(label.extra.items()):
        if key in {
            "RECORD_TYPE",
            "PDS_VERSION_ID",
            "BANDS",
            "LINE_PREFIX_BYTES",
            "LINE_SUFFIX_BYTES",
        }:
            continue
        if isinstance(value, (str, int, float)) or (
            isinstance(value, list) and all(isinstance(v, (str, int, float)) for v in value)
        ):
            out.append(line(key, value))
    out += [
        "OBJECT                           = IMAGE",
        line("LINES", label.lines, indent=2),
        line("LINE_SAMPLES", label.line_samples, indent=2),
        line("BANDS", 1, indent=2),
        line("SAMPLE_TYPE", label.sample_type, indent=2),
        line("SAMPLE_BITS", label.sample_bits, indent=2),
        line("SCALING_FACTOR", float(label.scaling_factor), indent=2),
        line("OFFSET", float(label.offset), indent=2),
        line("INVALID_VALUE", [int(v) for v in label.invalid_values] or None, indent=2),
        line("COMPRESSION_TYPE", label.compression_type or "N/A", indent=2),
        line("Q_TABLE_ID", label.q_table_id or "N/A", indent=2),
        line("HUFFMAN_TABLE_ID", label.huffman_table_id or "N/A", indent=2),
        line("DATA_COMPRESSION_PERCENT_MEAN", label.data_compression_percent_mean, indent=2),
        "END_OBJECT                       = IMAGE",
        "END",
        "",
    ]
    return "\n".join(out)


def write_product(path_lbl: str | os.PathLike, dn: np.ndarray, label: TCLabel) -> TCLabel:
    """Write ``dn`` as a TC product: a detached PDS3 label plus an MSB 16-bit image.

    The image goes next to the label with the same stem and ``.img`` suffix. DN are stored
    as ``round((dn - OFFSET) / SCALING_FACTOR)`` in signed 16-bit; NaN pixels get the first
    INVALID_VALUE code. Both files are written atomically. ``read_image`` and GDAL's PDS
    driver read the result back. Returns the label as written (size and type updated).
    """
    path_lbl = Path(path_lbl)
    dn = np.asarray(dn, dtype=np.float64)
    if dn.ndim != 2:
        raise ImageError(f"image must be 2-D, got shape {dn.shape}", path_lbl)
    invalid = tuple(label.invalid_values) or DEFAULT_INVALID_VALUES
    written = TCLabel(**{**asdict(label), "corners": list(label.corners)})
    written.lines, written.line_samples = (int(s) for s in dn.shape)
    written.sample_type, written.sample_bits = "MSB_INTEGER", 16
    written.invalid_values = invalid
    finite = np.isfinite(dn)
    if finite.any():
        written.scene_average_dn = round(float(dn[finite].mean()), 3)
        written.scene_stdev_dn = round(float(dn[finite].std()), 3)
    counts = np.round((np.where(finite, dn, 0.0) - written.offset) / written.scaling_factor)
    lo = -32768 if min(invalid) < 0 else 0
    counts = np.clip(counts, max(lo, min(invalid) + 1) if min(invalid) < 0 else lo, 32767)
    counts = np.where(finite, counts, invalid[0]).astype(">i2")

    img_path = path_lbl.with_suffix(".img")
    written.path = str(path_lbl)
    atomic.write_bytes(img_path, counts.tobytes())
    atomic.write_text(path_lbl, format_label(written, img_path.name))
    return written
