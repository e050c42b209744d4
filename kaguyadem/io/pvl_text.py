"""PDS3 label text: cut from the head of a product's file, parsed by pvl (once per text in a
process), flattened to its keywords, and pvl's values made plain.

Used by :mod:`kaguyadem.io.pds`; imports only the standard library, pvl (lazily) and the
package's errors.
"""

from __future__ import annotations

import datetime as _dt
import re
from pathlib import Path
from typing import Any

from ..errors import LabelError

END_RE = re.compile(rb"(?mi)^[ \t]*END[ \t]*\r?$")


def label_text_from_bytes(raw: bytes, path: Path) -> str:
    """Cut the label off the head of an attached-label file (up to the END statement)."""
    match = END_RE.search(raw)
    if match is None:
        raise LabelError("no END statement: label is truncated or not a PDS3 label", path)
    return raw[: match.end()].decode("latin-1")  # latin-1 decodes any byte


def looks_like_label(head: bytes) -> bool:
    """Whether a file's first bytes start a PDS3 label."""
    text = head.lstrip()[:64].upper()
    return text.startswith(b"PDS_VERSION_ID") or text.startswith(b"CCSD") or b"PDS3" in text


#: Label texts already parsed in this process, and what pvl made of them: a stage reads one
#: product's label several times (the image, the label, the rewrite), and pvl takes about
#: 0.1 s a label. Keyed by the text itself, so a changed label is parsed again.
PARSED: dict[str, Any] = {}
PARSED_MAX = 32


def parse_label_text(text: str, path: Path) -> Any:
    import copy

    import pvl

    if text not in PARSED:
        try:
            module = pvl.loads(text)
        except Exception as exc:  # pvl raises several exception types
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise LabelError(f"garbled label: {msg}", path) from exc
        if len(PARSED) >= PARSED_MAX:
            PARSED.pop(next(iter(PARSED)))
        PARSED[text] = module
    return copy.deepcopy(PARSED[text])  # a copy: callers may change what they are given


def plain(value: Any) -> Any:
    """Strip pvl units and one-element lists; turn dates into ISO strings."""
    if hasattr(value, "value") and hasattr(value, "units"):
        value = value.value
    if isinstance(value, (list, tuple)) and len(value) == 1:
        return plain(value[0])
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, (set, frozenset)):
        return sorted(plain(v) for v in value)
    if isinstance(value, (_dt.datetime, _dt.date, _dt.time)):
        return value.isoformat().replace("+00:00", "")
    return value


def flatten(module: Any) -> tuple[dict[str, Any], dict[str, str]]:
    """Top-level keywords, then those of nested objects/groups (IMAGE wins for its keys).

    Also returns, for each keyword taken from a nested object, the (outermost) object's name.
    """
    flat: dict[str, Any] = {}
    where: dict[str, str] = {}
    nested: list[tuple[str, Any]] = []
    for key, value in module.items():
        if hasattr(value, "items") and not isinstance(value, (str, bytes)):
            nested.append((str(key).upper(), value))
        else:
            flat.setdefault(str(key).upper(), value)
    for name, obj in nested:
        for key, value in flatten(obj)[0].items():
            if name == "IMAGE" or key not in flat:
                flat[key] = value
                where[key] = name
    return flat, where


def unit_of(value: Any) -> str | None:
    """The unit of a pvl quantity (or of a one-element list of one), else None."""
    if isinstance(value, (list, tuple)) and len(value) == 1:
        value = value[0]
    units = getattr(value, "units", None)
    return None if units is None else str(units)
