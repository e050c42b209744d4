"""Simulate the onboard DCT compression of Kaguya Terrain Camera images.

TC images were compressed onboard with baseline-JPEG-style 8x8 DCT quantization using one of
32 quantization tables (``Q_TABLE_ID`` in the label, e.g. ``SF008S_A``). Only quantization loses
information, so DCT -> quantize -> dequantize -> IDCT reproduces the compression noise exactly
up to the integer DCT arithmetic of the real coder; entropy coding is irrelevant.

Quantization tables live in a registry read from YAML (built-in:
``kaguyadem/data/qtables.yaml``). Only ``SF008S_A`` is JAXA's own table; the other 31 built-in
entries are *stand-ins derived from the JPEG Annex K luminance table* (``source: derived``)
because JAXA has not published them. A user file holding JAXA's real tables (same format) can
be layered on top with :func:`set_registry_file` or ``load_registry(extra_path=...)``; its
entries override the built-ins by name.

Simulator conventions (see :func:`compress`):

* 8x8 blocks aligned to the image origin; sizes that are not multiples of 8 are padded by
  edge replication (as libjpeg does) and cropped back.
* Level shift by half the range, ``2**(bits-1)``: 512 for the 10-bit TC scale by default,
  ``2**(bit_length(max_dn)-1)`` when ``max_dn`` is given (128 for ``max_dn=255``).
* JPEG FDCT normalisation (orthonormal 2-D DCT-II, identical to JPEG's ``C(0)=1/sqrt2`` and
  ``1/4`` factors), ``round(F/Q)`` half away from zero (as libjpeg), dequantize, IDCT, round
  half up, clip to ``[0, max_dn]``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..constants import TC_ADC_BITS
from ..errors import ImageError, TableError

#: JPEG standard (ITU T.81 Annex K, Table K.1) luminance quantization table, natural order.
ANNEX_K_LUMINANCE: np.ndarray = np.array(
    [
        [16, 11, 10, 16, 24, 40, 51, 61],
        [12, 12, 14, 19, 26, 58, 60, 55],
        [14, 13, 16, 24, 40, 57, 69, 56],
        [14, 17, 22, 29, 51, 87, 80, 62],
        [18, 22, 37, 56, 68, 109, 103, 77],
        [24, 35, 55, 64, 81, 104, 113, 92],
        [49, 64, 78, 87, 103, 121, 120, 101],
        [72, 92, 95, 98, 112, 100, 103, 99],
    ],
    dtype=np.int64,
)

#: Largest raw TC count (10-bit A/D).
MAX_COUNT: int = 2**TC_ADC_BITS - 1

#: Default upper clip for DN images (the 16-bit container of Level-2B0 products).
DEFAULT_MAX_DN: float = 65535.0

#: Default level shift for DN images: half the 10-bit range, because TC DN are on the scale of
#: the 10-bit counts the onboard coder saw.
DEFAULT_LEVEL_SHIFT: float = float(2 ** (TC_ADC_BITS - 1))

_MAX_Q = 65535  # largest value a 16-bit DQT entry can hold
_SOURCES = ("JAXA", "derived", "estimated")


@dataclass(frozen=True)
class QTable:
    """One registry entry: ``values`` is an 8x8 int array in natural (row-major) order."""

    name: str
    source: str
    description: str
    values: np.ndarray
    path: str | None = None


def builtin_registry_path() -> Path:
    """Path of the built-in registry file ``kaguyadem/data/qtables.yaml``."""
    return Path(str(resources.files("kaguyadem") / "data" / "qtables.yaml"))


def annex_k_scaled(scale_percent: int, tilt: float = 0.0) -> np.ndarray:
    """Annex K luminance table scaled with the IJG formula, optionally tilted in frequency.

    ``q = (q_K * scale_percent + 50) // 100`` (libjpeg's ``jpeg_add_quant_table``), then, if
    ``tilt != 0``, multiplied by ``1 + tilt * ((u + v) / 14 - 0.5)`` (``u, v`` = vertical and
    horizontal frequency index) and rounded half up: ``tilt > 0`` quantizes high frequencies
    harder and low ones softer, ``tilt < 0`` flattens the table. Values are clamped to
    ``[1, 255]`` (baseline). This is how the ``source: derived`` stand-ins were made.
    """
    q = (ANNEX_K_LUMINANCE * int(scale_percent) + 50) // 100
    if tilt:
        u, v = np.meshgrid(np.arange(8), np.arange(8), indexing="ij")
        weight = 1.0 + tilt * ((u + v) / 14.0 - 0.5)
        q = np.floor(q * weight + 0.5).astype(np.int64)
    return np.clip(q, 1, 255).astype(np.int64)


# --------------------------------------------------------------------------- registry


def _parse_values(raw: Any, where: str, path: Path) -> np.ndarray:
    flat = raw
    if isinstance(raw, list) and len(raw) == 8 and all(isinstance(r, list) for r in raw):
        flat = [v for row in raw for v in row]
    ok = (
        isinstance(flat, list)
        and len(flat) == 64
        and all(isinstance(v, int) and not isinstance(v, bool) and 0 < v <= _MAX_Q for v in flat)
    )
    if not ok:
        raise TableError(
            f"{where}: 'values' must be 64 positive integers (<= {_MAX_Q}), natural row-major "
            "order, as a flat list or 8 rows of 8",
            path,
        )
    return np.array(flat, dtype=np.int64).reshape(8, 8)


def _read_table_file(path: str | os.PathLike) -> list[QTable]:
    import yaml

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise TableError(f"cannot read quantization-table file ({exc.strerror})", path) from exc
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise TableError(f"not valid YAML ({str(exc).splitlines()[0]})", path) from exc
    entries = doc.get("tables") if isinstance(doc, dict) else doc
    if not isinstance(entries, list) or not entries:
        raise TableError("expected a non-empty list of tables under the key 'tables'", path)
    out: list[QTable] = []
    seen: set[str] = set()
    for i, entry in enumerate(entries):
        where = f"table #{i + 1}"
        if not isinstance(entry, dict):
            raise TableError(f"{where}: expected a mapping with name, source, values", path)
        name = entry.get("name")
        if not isinstance(name, str) or not name.strip():
            raise TableError(f"{where}: missing or empty 'name'", path)
        name = name.strip()
        where = f"table {name!r}"
        if name in seen:
            raise TableError(f"duplicate table name {name!r}", path)
        seen.add(name)
        source = entry.get("source")
        if source not in _SOURCES:
            raise TableError(f"{where}: 'source' must be one of {', '.join(_SOURCES)}", path)
        description = entry.get("description", "")
        if not isinstance(description, str):
            raise TableError(f"{where}: 'description' must be a string", path)
        values = _parse_values(entry.get("values"), where, path)
        values.setflags(write=False)
        out.append(QTable(name, source, " ".join(description.split()), values, str(path)))
    return out


def load_registry(
    path: str | os.PathLike | None = None, extra_path: str | os.PathLike | None = None
) -> dict[str, QTable]:
    """Load a quantization-table registry (name -> :class:`QTable`, in file order).

    ``path`` defaults to the built-in file. Entries of ``extra_path`` (e.g. a user's file of
    JAXA's real tables, same format) replace entries of the same name in place; new names are
    appended. Raises :class:`TableError` naming the file if a file is malformed (not 64 positive
    integers, duplicate names, unknown source, ...).
    """
    registry = {t.name: t for t in _read_table_file(path or builtin_registry_path())}
    if extra_path is not None:
        for t in _read_table_file(extra_path):
            registry[t.name] = t
    return registry


_registry: dict[str, QTable] | None = None
_registry_file: Path | None = None


def set_registry_file(path: str | os.PathLike | None) -> None:
    """Layer a user's table file over the built-ins for all later lookups (``None`` resets).

    The file is read and validated immediately (raises :class:`TableError`).
    """
    global _registry, _registry_file
    new = load_registry(extra_path=path)
    _registry, _registry_file = new, (None if path is None else Path(path))


def registry() -> dict[str, QTable]:
    """The current registry (built-ins plus the file given to :func:`set_registry_file`)."""
    global _registry
    if _registry is None:
        _registry = load_registry(extra_path=_registry_file)
    return _registry


def table_names() -> list[str]:
    """Names of all registered tables in registry order (``SF008S_A`` first)."""
    return list(registry())


def _entry(name: str) -> QTable:
    reg = registry()
    if name not in reg:
        where = _registry_file if _registry_file is not None else builtin_registry_path()
        raise TableError(
            f"unknown quantization table {name!r}; known tables: {', '.join(reg)}", where
        )
    return reg[name]


def table(name: str) -> np.ndarray:
    """The 8x8 quantization table ``name`` (int64, natural order, a fresh copy)."""
    return _entry(name).values.copy()


def table_source(name: str) -> str:
    """``"JAXA"`` for JAXA's own tables, ``"derived"`` for the Annex-K-based stand-ins."""
    return _entry(name).source


def table_description(name: str) -> str:
    """The registry's description of table ``name``."""
    return _entry(name).description


# --------------------------------------------------------------------------- simulator


def dct_matrix() -> np.ndarray:
    """The orthonormal 8-point DCT-II matrix ``C`` (``F = C @ block @ C.T``), float64.

    Its 2-D use equals the JPEG FDCT ``F(u,v) = 1/4 C(u) C(v) sum f(x,y) cos.. cos..`` with
    ``C(0) = 1/sqrt(2)``.
    """
    k = np.arange(8)
    c = np.cos((2 * k[None, :] + 1) * k[:, None] * np.pi / 16.0) * 0.5
    c[0, :] = np.sqrt(1.0 / 8.0)
    return c


def dct_kron() -> np.ndarray:
    """``kron(C, C)`` (64 x 64, float64) with its entries that are exactly +-1/8 snapped to
    +-1/8: the row-major vector of ``C @ X @ C.T`` is ``kron(C, C) @ vec(X)``."""
    kron = np.kron(dct_matrix(), dct_matrix())
    eighths = np.round(kron * 8.0)
    return np.where(np.abs(kron * 8.0 - eighths) < 1e-9, eighths / 8.0, kron)


def _as_qtable(tbl: str | np.ndarray) -> np.ndarray:
    if isinstance(tbl, str):
        return table(tbl).astype(np.float64)
    q = np.asarray(tbl)
    if q.shape != (8, 8) or not np.all(np.isfinite(q)) or np.any(q <= 0):
        raise TableError(f"a quantization table must be 8x8 positive values, got {q.shape}")
    return q.astype(np.float64)


def _fill_nan_blocks(padded: np.ndarray) -> None:
    """Replace NaN in a (8k, 8m) array in place by its block's valid mean (else global mean)."""
    hb, wb = padded.shape[0] // 8, padded.shape[1] // 8
    blocks = padded.reshape(hb, 8, wb, 8)
    valid = ~np.isnan(blocks)
    count = valid.sum(axis=(1, 3))
    total = np.where(valid, blocks, 0.0).sum(axis=(1, 3), dtype=np.float64)
    overall = total.sum() / max(count.sum(), 1)
    mean = np.where(count > 0, total / np.maximum(count, 1), overall)
    fill = np.broadcast_to(mean[:, None, :, None], blocks.shape)
    blocks[~valid] = fill[~valid]


# libjpeg's ISLOW constants (jfdctint.c / jidctint.c): FIX(x) = round(x * 2**13)
_CONST_BITS = 13
_F0298, _F0390, _F0541, _F0765, _F0899, _F1175 = 2446, 3196, 4433, 6270, 7373, 9633
_F1501, _F1847, _F1961, _F2053, _F2562, _F3072 = 12299, 15137, 16069, 16819, 20995, 25172


def _descale(x: np.ndarray, n: int) -> np.ndarray:
    return (x + (1 << (n - 1))) >> n


def _islow_fdct_1d(data: np.ndarray, axis: int, first: bool, pass1_bits: int) -> np.ndarray:
    """One pass of libjpeg's jpeg_fdct_islow along ``axis`` (int64, output scaled by 8)."""
    x = [np.take(data, i, axis=axis) for i in range(8)]
    tmp0, tmp7 = x[0] + x[7], x[0] - x[7]
    tmp1, tmp6 = x[1] + x[6], x[1] - x[6]
    tmp2, tmp5 = x[2] + x[5], x[2] - x[5]
    tmp3, tmp4 = x[3] + x[4], x[3] - x[4]
    tmp10, tmp13, tmp11, tmp12 = tmp0 + tmp3, tmp0 - tmp3, tmp1 + tmp2, tmp1 - tmp2
    out: list[np.ndarray] = [tmp0] * 8
    if first:
        out[0], out[4] = (tmp10 + tmp11) << pass1_bits, (tmp10 - tmp11) << pass1_bits
        n = _CONST_BITS - pass1_bits
    else:
        out[0], out[4] = _descale(tmp10 + tmp11, pass1_bits), _descale(tmp10 - tmp11, pass1_bits)
        n = _CONST_BITS + pass1_bits
    z1 = (tmp12 + tmp13) * _F0541
    out[2] = _descale(z1 + tmp13 * _F0765, n)
    out[6] = _descale(z1 - tmp12 * _F1847, n)
    z1, z2, z3, z4 = tmp4 + tmp7, tmp5 + tmp6, tmp4 + tmp6, tmp5 + tmp7
    z5 = (z3 + z4) * _F1175
    tmp4, tmp5, tmp6, tmp7 = tmp4 * _F0298, tmp5 * _F2053, tmp6 * _F3072, tmp7 * _F1501
    z1, z2 = z1 * -_F0899, z2 * -_F2562
    z3, z4 = z3 * -_F1961 + z5, z4 * -_F0390 + z5
    out[7] = _descale(tmp4 + z1 + z3, n)
    out[5] = _descale(tmp5 + z2 + z4, n)
    out[3] = _descale(tmp6 + z2 + z3, n)
    out[1] = _descale(tmp7 + z1 + z4, n)
    return np.stack(out, axis=axis)


def _islow_idct_1d(data: np.ndarray, axis: int, first: bool, pass1_bits: int) -> np.ndarray:
    """One pass of libjpeg's jpeg_idct_islow along ``axis`` (int64, dequantized input)."""
    x = [np.take(data, i, axis=axis) for i in range(8)]
    z1 = (x[2] + x[6]) * _F0541
    tmp2, tmp3 = z1 - x[6] * _F1847, z1 + x[2] * _F0765
    tmp0, tmp1 = (x[0] + x[4]) << _CONST_BITS, (x[0] - x[4]) << _CONST_BITS
    tmp10, tmp13, tmp11, tmp12 = tmp0 + tmp3, tmp0 - tmp3, tmp1 + tmp2, tmp1 - tmp2
    tmp0, tmp1, tmp2, tmp3 = x[7], x[5], x[3], x[1]
    z1, z2, z3, z4 = tmp0 + tmp3, tmp1 + tmp2, tmp0 + tmp2, tmp1 + tmp3
    z5 = (z3 + z4) * _F1175
    tmp0, tmp1, tmp2, tmp3 = tmp0 * _F0298, tmp1 * _F2053, tmp2 * _F3072, tmp3 * _F1501
    z1, z2 = z1 * -_F0899, z2 * -_F2562
    z3, z4 = z3 * -_F1961 + z5, z4 * -_F0390 + z5
    tmp0, tmp1, tmp2, tmp3 = tmp0 + z1 + z3, tmp1 + z2 + z4, tmp2 + z2 + z3, tmp3 + z1 + z4
    n = _CONST_BITS - pass1_bits if first else _CONST_BITS + pass1_bits + 3
    out = [tmp10 + tmp3, tmp11 + tmp2, tmp12 + tmp1, tmp13 + tmp0]
    out += [tmp13 - tmp0, tmp12 - tmp1, tmp11 - tmp2, tmp10 - tmp3]
    return np.stack([_descale(v, n) for v in out], axis=axis)


def _islow_blocks(
    blocks: np.ndarray, q: np.ndarray, level_shift: float, lo: float, hi: float
) -> np.ndarray:
    """libjpeg ISLOW round trip on (..., 8, 8) blocks (axis -2 = line, -1 = sample)."""
    pass1_bits = 2 if level_shift <= 128 else 1  # libjpeg: 2 for 8-bit, 1 for 12-bit samples
    shift = int(round(level_shift))
    data = np.floor(blocks.astype(np.float64) + 0.5).astype(np.int64) - shift
    coeff = _islow_fdct_1d(data, -1, True, pass1_bits)  # rows first, as jfdctint.c
    coeff = _islow_fdct_1d(coeff, -2, False, pass1_bits)
    qi = q.astype(np.int64)
    divisor = qi * 8  # the FDCT output is scaled by 8
    level = np.sign(coeff) * ((np.abs(coeff) + divisor // 2) // divisor)
    recon = _islow_idct_1d(level * qi, -2, True, pass1_bits)  # columns first, as jidctint.c
    recon = _islow_idct_1d(recon, -1, False, pass1_bits)
    return np.clip(recon + shift, lo, hi).astype(np.float32)


def _float_blocks(
    blocks: np.ndarray, q: np.ndarray, level_shift: float, lo: float, hi: float
) -> np.ndarray:
    """Exact-DCT round trip on (..., 8, 8) blocks via one 64x64 float32 GEMM each way.

    Coefficients (0,0), (0,4), (4,0), (4,4) are signed pixel sums / 8, computed exactly, and
    the table division is done separately, so their ties round half away from zero exactly
    as in libjpeg (a DC tie occurs in ~1 block in 24 at SF008S_A for integer pixels).
    """
    kron = dct_kron()
    qflat = q.reshape(64).astype(np.float32)
    forward = kron.T.astype(np.float32)  # vec @ forward = F (row-major vec of C X C^T)
    inverse = kron.astype(np.float32)  # F @ inverse = pixels
    shape = blocks.shape
    vec = blocks.reshape(-1, 64).astype(np.float32) - np.float32(level_shift)
    coeff = vec @ forward
    coeff /= qflat
    coeff = np.trunc(coeff + np.copysign(np.float32(0.5), coeff))  # half away from 0 (libjpeg)
    coeff *= qflat
    recon = coeff @ inverse
    recon += np.float32(level_shift + 0.5)
    np.floor(recon, out=recon)  # round half up, as libjpeg's IDCT descale
    np.clip(recon, lo, hi, out=recon)
    return recon.reshape(shape)


def _quantize_image(
    padded: np.ndarray, q: np.ndarray, level_shift: float, lo: float, hi: float, dct: str
) -> np.ndarray:
    """DCT -> quantize -> dequantize -> IDCT -> round -> clip on a (8k, 8m) float array."""
    run = _float_blocks if dct == "float" else _islow_blocks
    h, w = padded.shape
    wb = w // 8
    out = np.empty((h, w), dtype=np.float32)
    budget = 131072 if dct == "float" else 16384  # blocks per strip (bounds temporaries)
    strip = 8 * max(1, min(h // 8, budget // max(wb, 1)))
    for y0 in range(0, h, strip):
        part = padded[y0 : y0 + strip]
        hb = part.shape[0] // 8
        blocks = part.reshape(hb, 8, wb, 8).transpose(0, 2, 1, 3)
        recon = run(blocks, q, level_shift, lo, hi)
        out[y0 : y0 + strip] = recon.transpose(0, 2, 1, 3).reshape(-1, w)
    return out


def compress(
    dn: np.ndarray,
    table: str | np.ndarray,
    *,
    max_dn: float | None = None,
    dn_per_count: float | None = None,
    level_shift: float | None = None,
    dct: str = "float",
    calibration: Any = None,
) -> np.ndarray:
    """Simulate onboard DCT compression of a DN image with a quantization table.

    Args:
        dn: 2-D image (any real dtype); NaN marks invalid pixels.
        table: a registry name (e.g. ``"SF008S_A"``) or an 8x8 array of positive values in
            natural order.
        max_dn: upper clip of the output. Default :data:`DEFAULT_MAX_DN` (65535, the 16-bit
            container; DN are not clipped at 1023 because calibrated DN may exceed it). When
            given, it also sets the level shift to ``2**(bit_length(max_dn)-1)`` (e.g.
            ``max_dn=255`` -> 128, ``1023`` -> 512), reproducing an 8- or 10-bit JPEG.
        dn_per_count: the paper applies the table to DN values directly (the default, ``None``).
            Onboard, the DCT ran on raw 10-bit counts before calibration; give the DN per raw
            count to divide DN into counts (rounded, clipped to 0..1023), compress the counts
            (level shift 512, clip 0..1023) and multiply back (output then not rounded to
            integer DN). ``max_dn`` then only clips the final DN.
        level_shift: override the level shift (default: 512, i.e. half the 10-bit range of
            the TC DN scale, or derived from ``max_dn`` as above).
        calibration: the onboard chain (``compression.chain: onboard``): a
            :class:`~kaguyadem.compression.calibration.Calibration` of this image. The DN are
            turned into raw counts (``to_counts``), the counts compressed (level shift 512,
            clip 0..1023) and decoded, and the calibration applied again, rounded to integer
            DN as L2B0 stores them (``to_dn(rounded=True)``). Excludes ``dn_per_count``.
        dct: ``"float"`` (default): exact orthonormal DCT in float32, the idealised coder.
            ``"islow"``: a bit-exact emulation of libjpeg(-turbo)'s integer ISLOW FDCT,
            quantizer and IDCT (verified pixel-identical to Pillow's codec for 8-bit images;
            for level shifts > 128 it uses libjpeg's 12-bit constant ``PASS1_BITS=1``); input
            is rounded to integers and the table must be integer. About 4-6x slower. The
            onboard coder's DCT arithmetic is not documented; the two differ by +-1 DN on
            ~20% of pixels at SF008S_A with the same RMS error.

    Returns:
        float32 image of the same shape: the compressed-then-decompressed DN, NaN where ``dn``
        was NaN. NaN pixels are filled with their 8x8 block's valid mean (the image's valid
        mean for all-NaN blocks) for the transform, then restored.
    """
    image = np.asarray(dn)
    if image.ndim != 2 or image.size == 0:
        raise ImageError(f"compress needs a non-empty 2-D image, got shape {image.shape}")
    if not np.issubdtype(image.dtype, np.number) or np.iscomplexobj(image):
        raise ImageError(f"compress needs a real-valued image, got dtype {image.dtype}")
    q = _as_qtable(table)
    if dct not in ("float", "islow"):
        raise ImageError(f"dct must be 'float' or 'islow', got {dct!r}")
    if dct == "islow" and not np.array_equal(q, np.round(q)):
        raise TableError("dct='islow' needs an integer quantization table")
    nan_mask = np.isnan(image) if np.issubdtype(image.dtype, np.floating) else None
    if nan_mask is not None and not nan_mask.any():
        nan_mask = None
    if nan_mask is not None and nan_mask.all():
        return np.full(image.shape, np.nan, dtype=np.float32)

    hi_dn = DEFAULT_MAX_DN if max_dn is None else float(max_dn)
    if calibration is not None:
        if dn_per_count is not None:
            raise ImageError("give calibration or dn_per_count, not both")
        counts = calibration.to_counts(image)  # NaN stays NaN
        out = compress(counts, q, max_dn=float(MAX_COUNT), level_shift=level_shift, dct=dct)
        dn_out = np.minimum(calibration.to_dn(np.nan_to_num(out), rounded=True), np.float32(hi_dn))
        if nan_mask is not None:
            dn_out[nan_mask] = np.nan
        return np.ascontiguousarray(dn_out)
    if dn_per_count is not None:
        if not dn_per_count > 0:
            raise ImageError(f"dn_per_count must be positive, got {dn_per_count}")
        work = np.clip(np.rint(image / float(dn_per_count)), 0, MAX_COUNT)
        shift = DEFAULT_LEVEL_SHIFT if level_shift is None else float(level_shift)
        lo, hi = 0.0, float(MAX_COUNT)
    else:
        work = image
        if level_shift is not None:
            shift = float(level_shift)
        elif max_dn is not None:
            shift = float(2 ** (max(int(np.ceil(hi_dn)), 1).bit_length() - 1))
        else:
            shift = DEFAULT_LEVEL_SHIFT
        lo, hi = 0.0, hi_dn

    h, w = image.shape
    ph, pw = (-h) % 8, (-w) % 8
    padded = np.pad(work.astype(np.float32, copy=False), ((0, ph), (0, pw)), mode="edge")
    if nan_mask is not None:
        _fill_nan_blocks(padded)  # np.pad returned a new array: safe to fill in place
    out = _quantize_image(padded, q, shift, lo, hi, dct)[:h, :w]
    if dn_per_count is not None:
        out = np.clip(out * np.float32(dn_per_count), 0.0, hi_dn).astype(np.float32)
    if nan_mask is not None:
        out[nan_mask] = np.nan
    return np.ascontiguousarray(out)


