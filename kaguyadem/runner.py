"""Glue for the workflow scripts: logging, thread limits and one-line errors.

Every ``workflow/scripts/*.py`` is a ``main(...)`` of plain arguments, called as
``run(main, snakemake, ...)`` under ``if "snakemake" in globals():``. :func:`run` sends
everything the job prints and logs to the rule's ``log:`` file, limits the thread pools to
the rule's ``threads:``, lets malloc reuse freed memory (:func:`reuse_freed_memory`), and turns a :class:`~kaguyadem.errors.KaguyaDemError` into a
one-line message ``error: <path>: <problem>`` on stderr (and in the log) with exit status 1.
Outputs are written atomically by the library, so a failed job leaves nothing partial behind.

Console: with a log file, a job shows on the console only its warnings and errors (log
records of level WARNING and above, the one-line error, the traceback of an unexpected
failure); its progress lines and plain output go to the log file only, so that a workflow
of hundreds of jobs prints a line per job (Snakemake's), not walls of job output.

This module imports only the standard library (it runs before every job's real work).
"""

from __future__ import annotations

import logging
import os
import sys
import traceback
from collections.abc import Callable
from typing import Any

from .errors import KaguyaDemError

log = logging.getLogger("kaguyadem")

_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


def set_threads(threads: int | None) -> None:
    """Limit OpenCV, BLAS/OpenMP and torch to ``threads`` threads (if given).

    Sets the environment variables the libraries read when they load (OpenCV's
    ``OPENCV_FOR_THREADS_NUM`` included) and calls their setters if they are loaded already,
    so nothing is imported here.
    """
    if not threads:
        return
    threads = max(1, int(threads))
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(threads)
    os.environ["OPENCV_FOR_THREADS_NUM"] = str(threads)
    if "cv2" in sys.modules:
        sys.modules["cv2"].setNumThreads(threads)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(threads)


#: glibc's ``mallopt`` parameters (malloc.h) and the values :func:`reuse_freed_memory` sets.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_MMAP_THRESHOLD_BYTES = 1 << 30
_TRIM_THRESHOLD_BYTES = (1 << 31) - 1


def reuse_freed_memory() -> bool:
    """Let glibc's malloc keep freed blocks for the next allocation instead of returning
    them to the kernel; returns whether it was set.

    By default every array over a threshold (128 kB, rising to 32 MB as the process goes) is
    mapped afresh and unmapped when freed, and the kernel zeroes each of its pages on first
    touch again: on a full TC frame (4656 x 3208, 120 MB a float64 array) an ``apply`` spent
    a third of its CPU time there (``benchmarks/archive_cost.py``; docs/apply.md). Arrays
    under 1 GB now come from the heap, which is trimmed only past 2 GB free. Numbers are
    unchanged; the peak memory is a few percent higher. Not on other C libraries, nor with
    ``KAGUYADEM_MALLOC=system`` in the environment (the malloc's own defaults)."""
    if os.environ.get("KAGUYADEM_MALLOC", "") == "system" or not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (musl, ...)
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(
        mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_BYTES)
        and mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD_BYTES)
    )


class _Tee:
    """A text stream that writes to several streams."""

    def __init__(self, *streams: Any) -> None:
        self.streams = streams

    def write(self, text: str) -> int:
        for stream in self.streams:
            stream.write(text)
        return len(text)

    def flush(self) -> None:
        for stream in self.streams:
            stream.flush()

    def isatty(self) -> bool:
        return False


def setup_logging(
    log_path: str | None = None,
    level: int = logging.INFO,
    console_level: int | None = None,
) -> None:
    """Log records to stderr; with ``log_path``, everything also (or only) to that file.

    Without ``log_path`` (the CLI) records of ``level`` and above go to stderr. With it, the
    job's stdout and stderr are redirected into the file, records of ``level`` and above are
    written there, and only records of ``console_level`` and above (default WARNING) also
    reach the console. So a rule's ``log:`` file holds everything its job printed
    (progress, per-epoch summaries, warnings and the final error line).
    """
    if not log_path:
        logging.basicConfig(
            level=level,
            format=_FORMAT,
            handlers=[logging.StreamHandler(sys.stderr)],
            force=True,
        )
        return
    os.makedirs(os.path.dirname(log_path) or ".", exist_ok=True)
    fh = open(log_path, "a", buffering=1)  # noqa: SIM115 - lives as long as the job
    sys.stdout = _Tee(fh)
    sys.stderr = _Tee(fh)
    to_file = logging.StreamHandler(fh)
    to_file.setLevel(level)
    to_console = logging.StreamHandler(sys.__stderr__)
    to_console.setLevel(logging.WARNING if console_level is None else console_level)
    logging.basicConfig(
        level=min(level, to_console.level),
        format=_FORMAT,
        handlers=[to_file, to_console],
        force=True,
    )


def _to_console_and_log(text: str) -> None:
    """``text`` (one line) on the real stderr and, if redirected, in the job's log."""
    print(text, file=sys.stderr, flush=True)
    if sys.stderr is not sys.__stderr__:
        print(text, file=sys.__stderr__, flush=True)


def run(main: Callable[..., Any], snakemake: Any | None = None, /, **kwargs: Any) -> Any:
    """Run ``main(**kwargs)`` as a workflow step (see module docstring).

    ``snakemake`` is the object Snakemake injects into scripts; its ``log[0]`` and
    ``threads`` are used when present.
    """
    log_path = None
    threads = None
    if snakemake is not None:
        log_path = snakemake.log[0] if len(snakemake.log) else None
        threads = getattr(snakemake, "threads", None)
    set_threads(threads)
    reuse_freed_memory()
    setup_logging(log_path)
    try:
        return main(**kwargs)
    except KaguyaDemError as exc:
        _to_console_and_log(f"error: {exc}")
        sys.exit(1)
    except Exception:
        log.error("unexpected failure:\n%s", traceback.format_exc())
        raise
