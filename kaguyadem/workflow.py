"""Configuration checks for the Snakemake workflow (beyond the JSON schema).

``config/schema.yaml`` checks types and ranges (Snakemake's ``validate``); this module
checks what a schema cannot: table names against the registry, a catalog folder that
exists, DEM tables/methods that are part of the run. Errors are one line naming the
config file.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .compression import jpeg
from .errors import ConfigError, TableError
from .methods import LEARNED as LEARNED_METHODS


@dataclass
class Settings:
    """Derived settings the rules use."""

    tables: list[str]
    methods: list[str]
    learned_methods: list[str]
    dem_tables: list[str]
    dem_methods: list[str]
    scenes: list[str]
    split_kwargs: dict[str, Any] = field(default_factory=dict)


def schema_error_line(config_path: str, exc: BaseException) -> str:
    """One line for a schema violation: ``<file>: invalid config: <key path>: <message>``."""
    cause: Any = exc.__cause__ or exc.__context__
    while cause is not None and not hasattr(cause, "absolute_path"):
        cause = cause.__cause__ or cause.__context__
    if cause is not None:
        where = "/".join(str(p) for p in cause.absolute_path) or "(top level)"
        message = " ".join(str(cause.message).split())
        return f"{config_path}: invalid config at {where}: {message}"
    text = " ".join(str(exc).split())
    return f"{config_path}: invalid config: {text[:300]}"


def _holds(data: Any, keys: list[str]) -> bool:
    for key in keys:
        if not isinstance(data, Mapping) or key not in data:
            return False
        data = data[key]
    return True


def config_file_holding(files: list[str], keys: list[str]) -> str:
    """The config file whose value of the key path ``keys`` the run uses.

    ``files`` are in the order Snakemake merges them (later ones win); the last one that
    sets the key is returned, or the last file when none does (the key is missing, or the
    file cannot be read). So an error about a key names the file that holds it, the user's
    overlay or ``config/config.yaml``.
    """
    import yaml

    for path in reversed(files):
        try:
            with open(path) as fh:
                data = yaml.safe_load(fh)
        except (OSError, yaml.YAMLError):
            continue
        if keys and _holds(data, keys):
            return path
    return files[-1]


def schema_error_keys(exc: BaseException) -> list[str]:
    """The key path of a schema violation (the unexpected key of an ``additionalProperties``
    error included), ``[]`` when the exception does not say."""
    import re

    cause: Any = exc.__cause__ or exc.__context__
    while cause is not None and not hasattr(cause, "absolute_path"):
        cause = cause.__cause__ or cause.__context__
    if cause is None:
        return []
    keys = [str(p) for p in cause.absolute_path]
    extra = re.search(r"'([^']+)' (?:was|were) unexpected", str(cause.message))
    return keys + [extra.group(1)] if extra else keys


def config_error_keys(problem: str) -> list[str]:
    """The first dotted key (``compression.tables``) or block (``stereo:``) a
    :func:`check_config` message names, as a key path."""
    import re

    match = re.search(r"\b([a-z_]+(?:\.[a-z_]+)+)\b|^([a-z_]+):", problem)
    if match is None:
        return []
    return (match.group(1) or match.group(2)).split(".")


def _names(value: Any) -> list[str]:
    return list(value) if isinstance(value, (list, tuple)) else [value]


def check_stereo_params(stereo: Any, config_path: str) -> None:
    """The ``stereo:`` block against :class:`kaguyadem.stereo.params.MatchParams`.

    An unknown key or a bad value fails here (``snakemake -n``), naming the config file and
    the key, instead of inside every disparity job.
    """
    from .stereo.params import make_params

    if not isinstance(stereo, dict):
        raise ConfigError("stereo: must be a mapping of MatchParams fields", config_path)
    try:
        make_params(stereo)
    except ConfigError as exc:
        raise ConfigError(f"stereo: {exc.problem}", config_path) from None


def check_config(config: dict[str, Any], config_path: str | os.PathLike) -> Settings:
    """Check the cross-field rules of a (schema-valid) config; return derived settings.

    Raises :class:`~kaguyadem.errors.ConfigError` naming ``config_path``. With no
    ``catalog.textures`` the texture split's names (``split.texture_test_sources``,
    ``texture_val_sources``) say nothing and are cleared in ``config``; with textures, each
    name must be one of their sources.
    """
    path = str(config_path)
    comp = config.get("compression", {})
    table_file = comp.get("table_file")
    if table_file:
        if not Path(table_file).is_file():
            raise ConfigError(f"compression.table_file {table_file} does not exist", path)
        try:
            jpeg.set_registry_file(table_file)
        except TableError as exc:
            raise ConfigError(f"compression.table_file: {exc}", path) from exc
    known = jpeg.table_names()
    wanted = comp.get("tables", "all")
    tables = known if wanted == "all" else _names(wanted)
    unknown = [t for t in tables if t not in known]
    if unknown:
        raise ConfigError(
            f"unknown quantization table {unknown[0]!r} in compression.tables; known tables: "
            + ", ".join(known),
            path,
        )
    if len(set(tables)) != len(tables):
        raise ConfigError("compression.tables lists a table twice", path)

    catalog = config.get("catalog", {})
    if catalog.get("source") == "folder":
        folder = catalog.get("folder")
        if not folder:
            raise ConfigError("catalog.source is 'folder' but catalog.folder is not set", path)
        if not Path(folder).is_dir():
            raise ConfigError(f"catalog.folder {folder} is not a folder", path)
    pinned = config.get("pairs", {}).get("pinned")
    if pinned and not Path(pinned).is_file():
        raise ConfigError(f"pairs.pinned {pinned} does not exist", path)

    check_stereo_params(config.get("stereo") or {}, path)
    methods = list(config.get("methods", []))
    learned = [m for m in methods if m in LEARNED_METHODS]
    dem = config.get("dem", {})
    dem_tables = list(dem.get("tables", []))
    for t in dem_tables:
        if t not in tables:
            raise ConfigError(f"dem.tables: table {t!r} is not in compression.tables", path)
    dem_methods = [m for m in dem.get("methods", []) if m != "none"]
    for m in dem_methods:
        if m not in methods:
            raise ConfigError(f"dem.methods: method {m!r} is not in methods", path)
    apply_model = config.get("apply", {}).get("model")
    own_model = bool(config.get("apply", {}).get("model_dir"))
    if apply_model and apply_model not in learned and apply_model != "dequant" and not own_model:
        raise ConfigError(
            f"apply.model {apply_model!r} is neither dequant nor a learned method of this run",
            path,
        )
    apply = config.get("apply", {})
    if apply.get("source") == "folder":
        _check_apply_folder(apply, path)
    elif not apply.get("pairs") and not dem_tables:
        raise ConfigError("apply.pairs is empty and dem.tables is empty: nothing to apply to", path)

    split = config.get("split", {})
    for t in split.get("holdout_tables", []):
        if t not in tables:
            raise ConfigError(
                f"split.holdout_tables: table {t!r} is not in compression.tables", path
            )
    tile = config.get("tiles", {})
    if tile.get("stride", 8) > tile.get("size", 256):
        raise ConfigError("tiles.stride is larger than tiles.size (pixels would be skipped)", path)

    synthetic = config.get("synthetic", {})
    n_pairs = int(synthetic.get("n_pairs", 0))
    textures = list(catalog.get("textures") or [])
    if textures and catalog.get("source") != "synthetic":
        raise ConfigError("catalog.textures needs catalog.source: synthetic", path)
    sources = _check_textures(textures, path)
    for key in ("texture_test_sources", "texture_val_sources"):
        if not textures and isinstance(config.get("split"), dict):
            # no texture scenes, nothing to split by source: an overlay that turns the
            # textures off (``catalog.textures: []``) need not also clear the defaults' names
            config["split"][key] = []
            continue
        unknown = sorted(set(split.get(key) or []) - set(sources))
        if unknown:
            raise ConfigError(
                f"split.{key} names {', '.join(unknown)}, not a texture source of the run "
                f"({', '.join(sources) or 'catalog.textures is empty'})",
                path,
            )
    n_scenes = n_pairs + len(textures) * int(synthetic.get("texture_pairs", 1))
    scenes = (
        [f"scene{i:02d}" for i in range(n_scenes)] if catalog.get("source") == "synthetic" else []
    )
    return Settings(
        tables=tables,
        methods=methods,
        learned_methods=learned,
        dem_tables=dem_tables,
        dem_methods=dem_methods,
        scenes=scenes,
        split_kwargs={
            "by": split.get("by", "pair"),
            "test_fraction": float(split.get("test_fraction", 0.1)),
            "min_test_pairs": int(split.get("min_test_pairs", 2)),
            "seed": int(split.get("seed", 0)),
            "texture_test_sources": list(split.get("texture_test_sources") or []),
        },
    )


def _check_textures(textures: list[str], path: str) -> list[str]:
    """``catalog.textures``: every texture exists (``bundled:<name>`` among the package's),
    and no two share a source name (the split groups texture scenes by it); returns the
    source names."""
    from .errors import KaguyaDemError
    from .scene import texture as _texture

    seen: dict[str, str] = {}
    for t in textures:
        try:
            _texture.resolve_texture_path(t)
        except KaguyaDemError as exc:
            raise ConfigError(f"catalog.textures: {exc}", path) from exc
        name = _texture.texture_source(t)
        if name in seen:
            raise ConfigError(
                f"catalog.textures: {seen[name]} and {t} have the same source name {name!r}",
                path,
            )
        seen[name] = t
    return list(seen)


def _check_apply_folder(apply: Mapping[str, Any], path: str) -> None:
    """``apply: {source: folder}``: the folder, and the files it names, exist."""
    folder = apply.get("folder")
    if not folder:
        raise ConfigError("apply.source is 'folder' but apply.folder is not set", path)
    if not Path(folder).is_dir():
        raise ConfigError(f"apply.folder {folder} is not a folder", path)
    for key in ("weights", "prior"):
        if apply.get(key) and not Path(apply[key]).is_file():
            raise ConfigError(f"apply.{key} {apply[key]} does not exist", path)
    model_dir = apply.get("model_dir")
    if model_dir and not (Path(model_dir) / "model.json").is_file():
        raise ConfigError(f"apply.model_dir {model_dir} holds no model.json", path)
