"""kaguya-dem: remove onboard DCT-compression noise from Kaguya TC stereo disparity and DEMs.

``kaguyadem.__version__`` is the installed package's version (``kaguyadem --version``); it
is looked up on first access, so ``import kaguyadem`` stays free of work.
"""

from __future__ import annotations

from pathlib import Path


def _version() -> str:
    """The installed distribution's version, else the ``version`` of the checkout's pyproject."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("kaguyadem")
    except PackageNotFoundError:
        import tomllib

        pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
        try:
            return str(tomllib.loads(pyproject.read_text())["project"]["version"])
        except (OSError, KeyError, tomllib.TOMLDecodeError):
            return "unknown"


def __getattr__(name: str) -> str:
    if name == "__version__":
        return _version()
    raise AttributeError(f"module 'kaguyadem' has no attribute {name!r}")
