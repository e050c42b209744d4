"""Read and write Kaguya Terrain Camera PDS3 products (labels and 16-bit images).

Two label dialects occur in the wild and both are read (with the PDS community's ``pvl``
parser, which handles both):

* JAXA product-search style: quoted strings, ``/* comments */``, ``OBJECT = IMAGE ...
  END_OBJECT = IMAGE``, ``ENCODING_TYPE`` inside IMAGE, attached labels with
  ``^IMAGE = 7609 <BYTES>`` (1-based byte offset into the same file), brace sets.
* Archive style: unquoted values, ``Object = IMAGE ... End_Object``, ``COMPRESSION_TYPE``
  inside IMAGE, detached ``^IMAGE = (NAME.img, 1 <BYTES>)``, one-element lists with units.

Images may be attached or detached, and detached images may be gzipped (``.img.gz``).

Quantities. :func:`read_image` returns the **stored DN** (the integer sample values exactly,
as float32, INVALID_VALUE codes as NaN); every stage works on them. Level-2B0 labels declare
them a scaled radiance (``IMAGE_VALUE_TYPE = RADIANCE``, ``SCALING_FACTOR = 0.013``): radiance
is the separate :func:`to_radiance`, which no stage calls. :func:`write_product` stores DN as
given and keeps SCALING_FACTOR and OFFSET as read. Keywords, units, sources: ``docs/pds.md``.
"""

from __future__ import annotations

import gzip
import os
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ImageError, LabelError
from . import atomic, safety
from .pvl_text import (
    END_RE,
    flatten,
    label_text_from_bytes,
    looks_like_label,
    parse_label_text,
    plain,
    unit_of,
)

#: Invalid-value codes written by default (L2B0 convention).
DEFAULT_INVALID_VALUES: tuple[float, ...] = (-20000.0, -21000.0, -22000.0, -23000.0)

_SAMPLE_DTYPES: dict[tuple[str, int], str] = {
    **{(t, 16): ">i2" for t in ("MSB_INTEGER", "INTEGER")},
    **{(t, 16): ">u2" for t in ("MSB_UNSIGNED_INTEGER", "UNSIGNED_INTEGER")},
    ("LSB_INTEGER", 16): "<i2", ("LSB_UNSIGNED_INTEGER", 16): "<u2",
    ("MSB_INTEGER", 32): ">i4", ("LSB_INTEGER", 32): "<i4", ("MSB_INTEGER", 8): "i1",
    **{(t, 8): "u1" for t in ("MSB_UNSIGNED_INTEGER", "LSB_UNSIGNED_INTEGER", "UNSIGNED_INTEGER")},
    ("IEEE_REAL", 32): ">f4", ("PC_REAL", 32): "<f4",
}  # fmt: skip

_CORNER_KEYS = ("UPPER_LEFT", "UPPER_RIGHT", "LOWER_LEFT", "LOWER_RIGHT")

#: TCLabel fields read as a plain number or string, and their keywords (see docs/pds.md).
_FLOAT_FIELDS = {k.lower(): k for k in (
    "DATA_COMPRESSION_PERCENT_MEAN SCENE_CENTER_LATITUDE SCENE_CENTER_LONGITUDE INCIDENCE_ANGLE "
    "EMISSION_ANGLE PHASE_ANGLE SOLAR_AZIMUTH_ANGLE SCENE_AVERAGE_DN SCENE_STDEV_DN").split()
} | {"spacecraft_altitude_km": "SPACECRAFT_ALTITUDE", "spacecraft_ground_speed_km_s":
     "SPACECRAFT_GROUND_SPEED", "corrected_sampling_interval_ms": "CORRECTED_SAMPLING_INTERVAL"}  # fmt: skip
_INT_FIELDS = {k.lower(): k for k in (
    "REVOLUTION_NUMBER FIRST_PIXEL_NUMBER SCENE_MINIMUM_DN SCENE_MAXIMUM_DN").split()}  # fmt: skip
_STR_FIELDS = {k.lower(): k for k in "SWATH_MODE_ID Q_TABLE_ID HUFFMAN_TABLE_ID "
               "ILLUMINATION_CONDITION CORRECTED_START_TIME".split()}  # fmt: skip
#: Keywords read into :class:`TCLabel` fields; the rest go to ``extra``.
_KNOWN_KEYS = frozenset(
    [*_FLOAT_FIELDS.values(), *_INT_FIELDS.values(), *_STR_FIELDS.values()]
    + "PRODUCT_ID INSTRUMENT_ID LINES LINE_SAMPLES SAMPLE_TYPE SAMPLE_BITS SCALING_FACTOR OFFSET "
    "INVALID_VALUE COMPRESSION_TYPE ENCODING_TYPE SATELLITE_MOVING_DIRECTION BANDS".split()
    + [f"{c}_{a}" for c in _CORNER_KEYS for a in ("LATITUDE", "LONGITUDE")]
)

#: Keywords of ``extra`` the writer does not copy (it writes its own, or another layout).
_NOT_COPIED = frozenset("RECORD_TYPE PDS_VERSION_ID RECORD_BYTES FILE_RECORDS LABEL_RECORDS "
                        "LINE_PREFIX_BYTES LINE_SUFFIX_BYTES".split())  # fmt: skip


@dataclass
class TCLabel:
    """The keywords of a TC Level-2B0 PDS3 label that kaguya-dem uses.

    Angles are in degrees, altitude in km, ``corners`` are ``(lat, lon)`` in degrees in the
    order upper-left, upper-right, lower-left, lower-right (image line 0 is "upper").
    ``q_table_id`` is ``None`` for uncompressed products (``Q_TABLE_ID = N/A``).
    ``satellite_moving_direction`` is the label's +1 / -1 (+1: TC1 looks forward, -1: TC2
    does; ``docs/pds.md``), None when missing or neither. ``spacecraft_ground_speed_km_s``
    (km/s) and ``corrected_sampling_interval_ms`` (ms) give the metres per line
    (:mod:`kaguyadem.dem.geometry`). ``scaling_factor`` / ``offset`` turn stored DN into
    radiance (:func:`to_radiance`); ``scene_*_dn`` describe the stored DN. Other keywords go to
    ``extra`` (values without units), their units to ``units`` and, for those not at the top
    level, the name of their OBJECT to ``objects``.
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
    spacecraft_ground_speed_km_s: float | None = None
    corrected_sampling_interval_ms: float | None = None
    illumination_condition: str | None = None
    corrected_start_time: str | None = None
    scene_average_dn: float | None = None
    scene_stdev_dn: float | None = None
    scene_minimum_dn: int | None = None
    scene_maximum_dn: int | None = None
    satellite_moving_direction: int | None = 1
    path: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    objects: dict[str, str] = field(default_factory=dict)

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
        corners, invalid = [list(c) for c in self.corners], list(self.invalid_values)
        out = {**asdict(self), "corners": corners, "invalid_values": invalid}
        return {**out, "compressed": self.compressed}


# --- label parsing ---------------------------------------------------------------------
def _open_bytes(path: Path, limit: int | None = None) -> bytes:
    opener = gzip.open if path.suffix.lower() == ".gz" else open
    try:
        with opener(path, "rb") as fh:
            return fh.read() if limit is None else fh.read(limit)
    except FileNotFoundError as exc:
        raise LabelError("file not found", path) from exc
    except (OSError, EOFError) as exc:
        raise ImageError(f"cannot read file ({exc})", path) from exc


def _na(value: Any) -> bool:
    return value is None or (
        isinstance(value, str) and value.strip().upper() in {"N/A", "NULL", "UNK", "NONE", ""}
    )


def _as_float(value: Any, key: str, path: Path) -> float | None:
    value = plain(value)
    if _na(value):
        return None
    try:
        return float(value)
    except (TypeError, ValueError) as exc:
        raise LabelError(f"{key} is not a number: {value!r}", path) from exc


def _as_int(value: Any, key: str, path: Path) -> int | None:
    number = _as_float(value, key, path)
    return None if number is None else safety.whole_number(number, key, value, path)


def _as_str(value: Any) -> str | None:
    value = plain(value)
    if _na(value):
        return None
    if isinstance(value, list):
        return ",".join(str(v) for v in value)
    return str(value).strip()


def _label_from_flat(flat: dict[str, Any], where: dict[str, str], path: Path) -> TCLabel:
    get = flat.get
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

    invalid = plain(get("INVALID_VALUE"))
    if invalid is None or _na(invalid):
        invalid_values: tuple[float, ...] = ()
    else:
        invalid_list = invalid if isinstance(invalid, list) else [invalid]
        invalid_values = safety.invalid_codes([v for v in invalid_list if not _na(v)], path)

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

    extra = {k: plain(v) for k, v in flat.items() if k not in _KNOWN_KEYS and k[0] != "^"}
    units = {k: u for k in extra if (u := unit_of(flat[k])) is not None}
    objects = {k: where[k] for k in extra if k in where}
    scaling = _as_float(get("SCALING_FACTOR"), "SCALING_FACTOR", path)
    offset = _as_float(get("OFFSET"), "OFFSET", path)

    return TCLabel(
        product_id=product_id,
        instrument_id=instrument,
        lines=lines,
        line_samples=samples,
        sample_type=sample_type,
        sample_bits=sample_bits,
        scaling_factor=1.0 if scaling is None else scaling,
        offset=0.0 if offset is None else offset,
        invalid_values=invalid_values,
        compression_type=compression,
        corners=corners,
        **{f: _as_float(get(k), k, path) for f, k in _FLOAT_FIELDS.items()},
        **{f: _as_int(get(k), k, path) for f, k in _INT_FIELDS.items()},
        **{f: _as_str(get(k)) for f, k in _STR_FIELDS.items()},
        satellite_moving_direction=moving if moving in (1, -1) else None,
        path=str(path),
        extra=extra,
        units=units,
        objects=objects,
    )


@dataclass
class ProductLocation:  # a product's label, its image file and first image byte (0-based)
    label: TCLabel
    image_path: Path
    byte_offset: int


def _find_detached_label(image_path: Path) -> Path | None:
    name = image_path.name
    stem = (name[: -len(".gz")] if name.lower().endswith(".gz") else name).rsplit(".", 1)[0]
    found = [c for x in (".lbl", ".LBL", ".Lbl") if (c := image_path.with_name(stem + x)).exists()]
    return found[0] if found else None


def _resolve_image_file(label_path: Path, name: str) -> Path:
    name = safety.image_file_name(name, label_path)  # a file of the label's own folder
    folder = label_path.parent
    candidates = [folder / name, folder / name.lower(), folder / name.upper()]
    candidates += [Path(f"{c}{gz}") for gz in (".gz", ".GZ") for c in candidates[:3]]
    for candidate in candidates:
        if candidate.exists():
            return candidate
    raise ImageError(f"image file {name} named by ^IMAGE not found", label_path)


def locate(path: str | os.PathLike) -> ProductLocation:
    path = Path(path)
    if not path.exists():
        raise LabelError("file not found", path)
    head = _open_bytes(path, 1 << 16)
    if not looks_like_label(head):
        if path.suffix.lower() == ".lbl":
            raise LabelError("not a PDS3 label (no PDS_VERSION_ID at the start)", path)
        label_path = _find_detached_label(path)
        if label_path is None:
            raise LabelError("no PDS3 label: not attached and no .lbl beside it", path)
        return locate(label_path)

    raw = head
    if END_RE.search(raw) is None:  # a long attached label: read more
        raw = _open_bytes(path, 1 << 22)
    text = label_text_from_bytes(raw, path)
    safety.check_label(text, path)  # its size, and what pvl could loop on
    module = parse_label_text(text, path)
    flat, where = flatten(module)
    label = _label_from_flat(flat, where, path)
    safety.check_image_size(label.lines, label.line_samples, path)

    raw_pointer = module.get("^IMAGE") if "^IMAGE" in module else flat.get("^IMAGE")
    pointer = plain(raw_pointer)
    record_bytes = _as_int(flat.get("RECORD_BYTES"), "RECORD_BYTES", path)
    last = (
        raw_pointer[-1] if isinstance(raw_pointer, (list, tuple)) and raw_pointer else raw_pointer
    )
    units_bytes = str(unit_of(last) or "").upper() == "BYTES"
    if pointer is None:
        raise LabelError("label has no ^IMAGE pointer", path)
    name, start = safety.image_pointer(pointer, path)  # (FILE, start), FILE or start
    image_path = path if name is None else _resolve_image_file(path, name)
    offset = start - 1 if units_bytes or record_bytes is None else (start - 1) * record_bytes
    safety.check_byte_offset(offset, path)
    return ProductLocation(label=label, image_path=image_path, byte_offset=offset)


def read_label(path: str | os.PathLike) -> TCLabel:
    """Read the PDS3 label of a TC product.

    ``path`` may be a detached label (``.lbl``), an image with an attached label, or an
    image (``.img`` / ``.img.gz``) with a detached label beside it. Raises
    :class:`~kaguyadem.errors.LabelError` naming the file for a missing or garbled label.
    """
    return locate(path).label


def read_stored(path: str | os.PathLike) -> tuple[np.ndarray, TCLabel]:
    """A TC product's stored sample values, unchanged (their own integer type, INVALID_VALUE
    codes included), and its label. ``path`` may be the label or the image (attached or
    detached, gzipped or not). Raises :class:`~kaguyadem.errors.ImageError` for a truncated
    image."""
    located = locate(path)
    label = located.label
    dtype = np.dtype(_SAMPLE_DTYPES[(label.sample_type, label.sample_bits)])
    prefix, suffix = safety.line_paddings(label.extra, label.path or path)
    samples_bytes = label.line_samples * dtype.itemsize
    line_bytes = prefix + samples_bytes + suffix
    need = located.byte_offset + label.lines * line_bytes
    raw = safety.read_bounded(located.image_path, need + 1)  # stops one byte past the image
    what = f"({label.lines} x {label.line_samples} {label.sample_type} {label.sample_bits}-bit)"
    if len(raw) < need:
        msg = f"image is truncated: {len(raw)} bytes, label needs {need} {what}"
        raise ImageError(msg, located.image_path)
    if located.image_path != Path(label.path or "") and len(raw) != need:  # detached
        size = f"{len(raw)} bytes" if len(raw) < need else f"more than {need} bytes"
        msg = f"image size does not match its label: {size}, label says {need} {what}"
        raise ImageError(msg, located.image_path)
    block = np.frombuffer(raw, np.uint8, label.lines * line_bytes, located.byte_offset)
    block = block.reshape(label.lines, line_bytes)[:, prefix : prefix + samples_bytes]
    return np.ascontiguousarray(block).view(dtype).reshape(label.shape), label


def read_image(path: str | os.PathLike) -> tuple[np.ndarray, TCLabel]:
    """A TC product's stored DN and its label: :func:`read_stored` as float32, codes as NaN.

    SCALING_FACTOR and OFFSET are not applied (:func:`to_radiance` does that).
    """
    counts, label = read_stored(path)
    dn = counts.astype(np.float32)
    dn[np.isin(counts, label.invalid_values)] = np.nan
    return dn, label


def to_radiance(dn: np.ndarray, label: TCLabel) -> np.ndarray:
    """Radiance from stored DN, ``dn * SCALING_FACTOR + OFFSET``, float32 (NaN stay NaN), in
    the label's ``extra["UNIT"]`` (W/m**2/micron/sr on L2B0). No stage uses it."""
    dn = np.asarray(dn, dtype=np.float64)
    return (dn * float(label.scaling_factor) + float(label.offset)).astype(np.float32)


# --- writing ---------------------------------------------------------------------------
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


_PLAIN_TOP = (
    "PRODUCT_ID INSTRUMENT_ID REVOLUTION_NUMBER SWATH_MODE_ID FIRST_PIXEL_NUMBER "
    "CORRECTED_START_TIME SATELLITE_MOVING_DIRECTION ILLUMINATION_CONDITION"
).split()
_DEGREES_TOP = (
    "SCENE_CENTER_LATITUDE SCENE_CENTER_LONGITUDE INCIDENCE_ANGLE EMISSION_ANGLE PHASE_ANGLE "
    "SOLAR_AZIMUTH_ANGLE"
).split()


def format_label(label: TCLabel, image_name: str) -> str:
    """Render ``label`` as a detached PDS3 label pointing at ``image_name``.

    Keywords of ``extra`` go where ``label.objects`` says they were read (top level, inside
    IMAGE, or in their own OBJECT), with the units of ``label.units``.
    """

    def line(key: str, value: Any, unit: str | None = None, indent: int = 0) -> str:
        text = _fmt(value)
        if unit and value is not None:
            text = f"{text} <{unit}>"
        return f"{' ' * indent}{key:<32} = {text}"

    def extras(obj: str | None, indent: int) -> list[str]:
        rows = []
        for key, value in sorted(label.extra.items()):
            if key in _NOT_COPIED or label.objects.get(key) != obj:
                continue
            items = value if isinstance(value, list) else [value]
            if all(isinstance(v, (str, int, float)) for v in items):
                rows.append(line(key, value, label.units.get(key), indent))
        return rows

    out = [
        line("PDS_VERSION_ID", "PDS3"),
        "/* kaguya-dem: TC Level-2B0 product (detached label) */",
        line("RECORD_TYPE", "UNDEFINED"),
        f'{"^IMAGE":<32} = ("{image_name}", 1 <BYTES>)',
        *(line(k, getattr(label, k.lower())) for k in _PLAIN_TOP),
        line("SPACECRAFT_ALTITUDE", label.spacecraft_altitude_km, "km"),
        line("SPACECRAFT_GROUND_SPEED", label.spacecraft_ground_speed_km_s, "km/s"),
        line("CORRECTED_SAMPLING_INTERVAL", label.corrected_sampling_interval_ms, "ms"),
    ]
    for corner, (lat, lon) in zip(_CORNER_KEYS, label.corners, strict=False):
        out.append(line(f"{corner}_LATITUDE", lat, "deg"))
        out.append(line(f"{corner}_LONGITUDE", lon, "deg"))
    out += [
        *(line(k, getattr(label, k.lower()), "deg") for k in _DEGREES_TOP),
        line("Q_TABLE_ID", label.q_table_id or "N/A"),
        line("HUFFMAN_TABLE_ID", label.huffman_table_id or "N/A"),
        line("DATA_COMPRESSION_PERCENT_MEAN", label.data_compression_percent_mean),
        *extras(None, 0),
        "OBJECT                           = IMAGE",
        line("COMPRESSION_TYPE", label.compression_type or "N/A", indent=2),
        line("LINES", label.lines, indent=2),
        line("LINE_SAMPLES", label.line_samples, indent=2),
        line("BANDS", 1, indent=2),
        line("SAMPLE_TYPE", label.sample_type, indent=2),
        line("SAMPLE_BITS", label.sample_bits, indent=2),
        line("SCALING_FACTOR", float(label.scaling_factor), indent=2),
        line("OFFSET", float(label.offset), indent=2),
        *(
            line(f"SCENE_{k}_DN", getattr(label, f"scene_{k.lower()}_dn"), indent=2)
            for k in ("MAXIMUM", "MINIMUM", "AVERAGE", "STDEV")
        ),  # fmt: skip
        line("INVALID_VALUE", [int(v) for v in label.invalid_values] or None, indent=2),
        *extras("IMAGE", 2),
        "END_OBJECT                       = IMAGE",
    ]
    for obj in sorted({o for o in label.objects.values() if o != "IMAGE"}):
        out += [f"{'OBJECT':<32} = {obj}", *extras(obj, 2), f"{'END_OBJECT':<32} = {obj}"]
    out += ["END", ""]
    return "\n".join(out)


def _statistic(old: float | None, new: float) -> float:
    """``old`` where it equals ``new`` at the decimals ``old`` was printed with, else ``new``."""
    text = "e" if old is None else repr(float(old))  # "2888.6": 1 decimal
    if "e" not in text and "n" not in text:
        if round(new, len(text.split(".")[1]) if "." in text else 0) == old:
            return float(old)
    return round(new, 3)


def write_product(
    path_lbl: str | os.PathLike, dn: np.ndarray, label: TCLabel, *, codes: np.ndarray | None = None
) -> TCLabel:
    """Write stored DN ``dn`` as a TC product: a detached PDS3 label plus an MSB 16-bit image.

    ``dn`` are stored DN as :func:`read_image` returns them; the image (same stem, ``.img``)
    holds ``round(dn)`` in signed 16-bit (clipped above the lowest negative INVALID_VALUE),
    NaN as the first INVALID_VALUE code, or as the code ``codes`` (the :func:`read_stored`
    values ``dn`` came from) holds there. SCALING_FACTOR and OFFSET are written as ``label``
    has them (they only relate DN to radiance: :func:`to_radiance`). SCENE_AVERAGE/STDEV/
    MINIMUM/MAXIMUM_DN (and SCENE_MODE_DN, INVALID_PIXELS, FILE_NAME where ``extra`` has them)
    describe the written image; a label value equal to its new value at the decimals it was
    printed with is kept, so writing what :func:`read_image` returned (with ``codes``)
    reproduces the stored values and the label. Both files are written atomically; GDAL's PDS
    driver reads them. Returns the label as written. (To keep a product's own label text and
    layout, :func:`kaguyadem.io.rewrite.rewrite_product`.)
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
    low = min(invalid) + 1 if min(invalid) < 0 else -32768
    counts = np.clip(np.round(np.where(finite, dn, 0.0)), max(low, -32768), 32767)
    if finite.any():
        valid = counts[finite]
        written.scene_average_dn = _statistic(label.scene_average_dn, float(valid.mean()))
        written.scene_stdev_dn = _statistic(label.scene_stdev_dn, float(valid.std()))
        written.scene_minimum_dn, written.scene_maximum_dn = int(valid.min()), int(valid.max())
        if "SCENE_MODE_DN" in written.extra:
            values, n = np.unique(valid, return_counts=True)
            written.extra["SCENE_MODE_DN"] = int(values[np.argmax(n)])
    fill = np.full(dn.shape, invalid[0])
    if codes is not None:
        if np.shape(codes) != dn.shape:
            msg = f"codes shape {np.shape(codes)} differs from image {dn.shape}"
            raise ImageError(msg, path_lbl)
        fill = np.where(np.isin(codes, invalid), codes, fill)
    counts = np.where(finite, counts, fill).astype(">i2")
    n_invalid = written.extra.get("INVALID_PIXELS")
    if isinstance(n_invalid, list) and len(n_invalid) == len(invalid):
        written.extra["INVALID_PIXELS"] = [int(np.sum(~finite & (counts == c))) for c in invalid]

    img_path = path_lbl.with_suffix(".img")
    if "FILE_NAME" in written.extra:
        written.extra["FILE_NAME"] = img_path.name
    written.path = str(path_lbl)
    label_bytes = format_label(written, img_path.name).encode("utf-8")  # before any write
    atomic.write_together([(img_path, counts.tobytes()), (path_lbl, label_bytes)])
    return written
