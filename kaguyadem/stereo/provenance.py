"""Which matcher settings a fitted correction belongs to, and whether a run uses them.

A correction is fitted to the residual ``d_c - d_u`` of one matcher: the per-table weights of
the ``dequant`` predictors (``results/dequant/gains/<table>.json``) and every learned model
(through the tiles' ``stats.json``, which ``model.json`` copies). The residual's size and
texture depend on the matcher's settings (at DN 200 the 9-px window's residual is 1.5-2 times
the 15-px window's, ``docs/dequant.md``), so a correction applied to a disparity matched with
other settings is wrong without any visible sign. The fitting stages therefore record
:func:`matcher_settings`, and ``apply`` compares them (:func:`settings_differences`) with the
settings it matches with, or adopts them when it is given none (:func:`settings_for`).

Every field that changes the disparity is recorded; only :data:`SPEED_ONLY` (the thread
count: the disparity is the same to the bit with 1, 2 and 4 threads) is left out. The
processing tiles are recorded: their seams move the disparity (tiles 128 x 512 against
64 x 256 on a 512 x 512 dark highland pair: RMS 0.0023 px, at most 0.26 px, 11 pixels'
validity; on a full 3110 x 4096 pair up to 0.013 px against 256 x 512, 128 x 1024 and
64 x 512 tiles).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

from ..errors import ConfigError
from .params import MatchParams, make_params

__all__ = ["SPEED_ONLY", "matcher_settings", "settings_differences", "settings_for"]

#: MatchParams fields that decide only the speed, not the disparity (left out of the record).
SPEED_ONLY: tuple[str, ...] = ("threads",)


def matcher_settings(params: MatchParams | Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The disparity-deciding settings of the matcher, resolved (defaults filled in).

    ``params`` as :func:`~kaguyadem.stereo.params.make_params` takes it (``None`` or ``{}``: the
    defaults). The result is JSON-serialisable, one entry per field except :data:`SPEED_ONLY`.
    """
    resolved = dataclasses.asdict(make_params(params))
    return {k: v for k, v in resolved.items() if k not in SPEED_ONLY}


def settings_differences(fitted: Mapping[str, Any], used: Mapping[str, Any]) -> list[str]:
    """The settings in which ``used`` departs from ``fitted``, as ``"window 15 -> 9"`` strings.

    Both are mappings of MatchParams fields (``used`` is resolved with the defaults, so ``{}``
    means the defaults). A field that ``fitted`` does not hold (a file from an older version,
    or a speed-only field) is not compared; a field that this version no longer knows is
    ignored. Empty: the same matcher.
    """
    recorded = _known(fitted)
    ref, now = matcher_settings(recorded), matcher_settings(used)
    return [f"{k} {ref[k]!r} -> {now[k]!r}" for k in sorted(recorded) if ref[k] != now[k]]


def settings_for(
    stereo: Mapping[str, Any] | None,
    fitted: Sequence[tuple[str, Mapping[str, Any] | None]],
    force: bool = False,
) -> tuple[dict[str, Any], list[str]]:
    """The matcher settings for applying corrections fitted with the recorded ``fitted``.

    ``fitted`` lists ``(file, settings)`` of every correction used (``settings`` None: the file
    records none, e.g. written by an older version; it is skipped). With ``stereo`` None the
    recorded settings are adopted (the first file's; they must agree with each other). With
    ``stereo`` given, a difference raises :class:`~kaguyadem.errors.ConfigError` naming the file
    and each differing setting, unless ``force``. Returns the settings to match with and the
    warnings to log (the differences accepted by ``force``, the files without a record).
    """
    records = []
    for path, recorded in fitted:
        if recorded is not None:
            try:
                matcher_settings(_known(recorded))
            except ConfigError as exc:
                raise ConfigError(f"recorded matcher settings: {exc.problem}", path) from None
            records.append((path, dict(recorded)))
    notes = [f"{path}: records no matcher settings; not checked" for path, s in fitted if s is None]
    if stereo is None:
        if not records:
            return {}, notes
        chosen = _known(records[0][1])
        records = records[1:]
    else:
        chosen = dict(stereo)
    for path, recorded in records:
        diffs = settings_differences(recorded, chosen)
        if not diffs:
            continue
        problem = f"fitted with other matcher settings ({'; '.join(diffs)})"
        if not force:
            raise ConfigError(f"{problem}; match with the settings it records, or force", path)
        notes.append(f"{path}: {problem}; applied anyway (force)")
    return chosen, notes


def _known(settings: Mapping[str, Any]) -> dict[str, Any]:
    """The entries of ``settings`` that are disparity-deciding fields of this version."""
    known = {f.name for f in dataclasses.fields(MatchParams)} - set(SPEED_ONLY)
    return {k: v for k, v in settings.items() if k in known}
