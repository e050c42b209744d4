"""Atomic file output: a file either exists whole or not at all.

Snakemake ignores the incomplete markers of jobs downstream of a checkpoint after an
interrupt, so a truncated output could be consumed silently. Every writer in the library
therefore writes to a temporary file in the destination folder and ``os.replace``s it into
place once it is complete, and the workflow's targets ask for every output of every job
(``workflow/rules/common.smk``), so a job that was stopped between two of its outputs is rerun.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ..errors import KaguyaDemError


def _check_writable_dir(folder: Path, target: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise KaguyaDemError(f"cannot create output folder ({exc.strerror})", target) from exc
    if not os.access(folder, os.W_OK | os.X_OK):
        raise KaguyaDemError("output folder is not writable", folder)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success rename it onto ``path``.

    The temporary file keeps the destination's suffix (or ``suffix``) so that writers that
    pick a format from the extension (GDAL, numpy, matplotlib) behave. If the body raises,
    the temporary file is removed and ``path`` is left untouched; a write that failed for
    want of space (``ENOSPC``, ``EFBIG`` under ``ulimit -f``, ``EDQUOT``) is raised as a
    :class:`~kaguyadem.errors.KaguyaDemError` naming ``path``: ``cannot write (<reason>)``.
    Once ``path`` is in place,
    temporary files of the same destination that were made before this one (left behind
    by a writer that was killed: SIGKILL runs no cleanup) are removed.
    """
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    _check_writable_dir(folder, target)
    ext = suffix if suffix is not None else "".join(target.suffixes[-1:])
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=f".tmp{ext}", dir=folder)
    os.close(fd)
    tmp = Path(tmp_name)
    started = tmp.stat().st_mtime
    try:
        yield tmp
        if tmp.exists():  # mkstemp makes 0600 files: give them the usual umask-based mode
            os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, target)
        _remove_stale(folder, target, started)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        # sidecar files some writers create next to the temp file (e.g. GDAL .aux.xml)
        for side in folder.glob(tmp.name + "*"):
            with contextlib.suppress(OSError):
                side.unlink()
        if isinstance(exc, OSError) and exc.errno in _FULL:  # a full disk, a file size limit
            raise KaguyaDemError(f"cannot write ({exc.strerror})", target) from exc
        raise


#: errno of a write that failed for want of space: full disk, file size limit, quota.
_FULL = frozenset({errno.ENOSPC, errno.EFBIG, errno.EDQUOT})


def _remove_stale(folder: Path, target: Path, before: float) -> None:
    """Remove temporary files of ``target`` (and their sidecars) older than ``before``."""
    for stale in folder.glob(f".{glob_escape(target.name)}.*.tmp*"):
        with contextlib.suppress(OSError):
            if stale.stat().st_mtime < before:
                stale.unlink()


def glob_escape(name: str) -> str:
    """``name`` with the glob metacharacters ``*?[`` escaped."""
    return "".join(f"[{c}]" if c in "*?[" else c for c in name)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_together(files: list[tuple[str | os.PathLike, bytes]]) -> None:
    """Write each ``(path, data)`` atomically, in order; if one fails, remove those of this
    call already in place (a product's image is not left without its label), then raise."""
    done: list[Path] = []
    try:
        for path, data in files:
            write_bytes(path, data)
            done.append(Path(path))
    except BaseException:
        for path in done:
            with contextlib.suppress(OSError):
                path.unlink()
        raise


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    write_bytes(path, text.encode("utf-8"))


def write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    write_text(path, json.dumps(obj, indent=2, sort_keys=False, default=_json_default) + "\n")


def write_csv(path: str | os.PathLike, frame: Any, **kwargs: Any) -> None:
    """Write a pandas DataFrame to CSV atomically (``index=False`` unless given)."""
    kwargs.setdefault("index", False)
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, **kwargs)


def save_figure(path: str | os.PathLike, fig: Any, dpi: int = 110) -> None:
    """Save a matplotlib figure as PNG atomically and close it."""
    import matplotlib.pyplot as plt

    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight", format="png")
    plt.close(fig)


def save_npz(path: str | os.PathLike, compresslevel: int = 1, **arrays: Any) -> None:
    """Save arrays into a deflate-compressed ``.npz`` atomically (read with ``np.load``).

    Level 1, not ``np.savez_compressed``'s 6: on tile shards (float32 images, disparities,
    residuals) it is about 2x faster for files 3% larger.
    """
    import zipfile

    import numpy as np

    with (
        atomic_path(path, suffix=".npz") as tmp,
        zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED, compresslevel=compresslevel) as zf,
    ):
        for name, value in arrays.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(value), allow_pickle=False)


def _json_default(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
