"""Errors that carry the offending file and a one-line description of the problem.

Every bad input the library can meet (a missing or garbled label, a truncated image, an
unknown quantization table, a corrupt checkpoint, ...) is raised as :class:`KaguyaDemError`
(or a subclass). Its ``str()`` is a single line ``"<path>: <problem>"`` so that the CLI and
the Snakemake scripts can print it as is and exit non-zero.
"""

from __future__ import annotations

import os


class KaguyaDemError(Exception):
    """A user-facing error: one line naming the file (if any) and the problem."""

    def __init__(self, problem: str, path: str | os.PathLike | None = None) -> None:
        self.problem = " ".join(str(problem).split())  # always a single line
        self.path = None if path is None else os.fspath(path)
        super().__init__(self.problem if self.path is None else f"{self.path}: {self.problem}")


class LabelError(KaguyaDemError):
    """A PDS3 label that is missing, unparsable or lacks a required keyword."""


class ImageError(KaguyaDemError):
    """Image data that do not match their label (truncated, wrong size, bad sample type)."""


class TableError(KaguyaDemError):
    """An unknown or malformed quantization table."""


class PairError(KaguyaDemError):
    """Stereo pairs that cannot be formed or matched (no overlap, no texture, ...)."""


class ConfigError(KaguyaDemError):
    """A workflow configuration that violates the schema or is inconsistent."""


class CheckpointError(KaguyaDemError):
    """A model checkpoint that is missing, corrupt or incompatible."""
