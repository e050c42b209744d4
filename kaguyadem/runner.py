"""Glue for the workflow scripts: logging, thread limits and one-line errors.

Every ``workflow/scripts/*.py`` is a ``main(...)`` of plain arguments, called as
``run(main, snakemake, ...)`` under ``if "snakemake" in globals():``. :func:`run` sends
log records to the rule's ``log:`` file, limits the thread pools to the rule's
``threads:``, and turns a :class:`~kaguyadem.errors.KaguyaDemError` into a one-line message
on stderr (and in the log) with exit status 1. Outputs are written atomically by the
library, so a failed job leaves nothing partial behind.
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


def set_threads(threads: int | None) -> None:
    """Limit OpenCV, BLAS/OpenMP and torch to ``threads`` threads (if given)."""
    if not threads:
        return
    threads = max(1, int(threads))
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(threads)
    try:
        import cv2

        cv2.setNumThreads(threads)
    except ImportError:  # pragma: no cover
        pass
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(threads)


class _Tee:
    """A text stream that writes to several streams (the console and the rule's log)."""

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


def setup_logging(log_path: str | None = None, level: int = logging.INFO) -> None:
    """Log records to stderr; with ``log_path``, stdout and stderr also go to that file.

    So a rule's ``log:`` file holds everything its job printed (progress, per-epoch
    summaries, warnings and the final error line), and the console still shows it.
    """
    if log_path:
        os.makedirs(os.path.dirname(log_path) or ".", exist_ok=True)
        fh = open(log_path, "a", buffering=1)  # noqa: SIM115 - lives as long as the job
        sys.stdout = _Tee(sys.__stdout__, fh)
        sys.stderr = _Tee(sys.__stderr__, fh)
    logging.basicConfig(
        level=level,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        handlers=[logging.StreamHandler(sys.stderr)],
        force=True,
    )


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
    setup_logging(log_path)
    set_threads(threads)
    try:
        return main(**kwargs)
    except KaguyaDemError as exc:
        log.error("%s", exc)
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(1)
    except Exception:
        log.error("unexpected failure:\n%s", traceback.format_exc())
        raise
