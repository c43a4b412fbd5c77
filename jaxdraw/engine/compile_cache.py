"""JAX's persistent compilation cache, so that a scene of the same shapes starts in about a second.

Compiling a scene's step takes seconds (12-17 s for a one-disk scene file on
two loaded cores); short runs and calibration members would spend most of
their time there. XLA's persistent cache keeps each compiled program on disk,
keyed by the program and the compiler's version, so a second run of the same
shapes loads it instead. :func:`enable` turns it on for this process; the
command lines call it unless given ``--no-cache``.

Where: ``$JAXDRAW_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/jaxdraw/xla``
(``~/.cache/jaxdraw/xla``). The folder may be deleted at any time; it only
costs the next run its compile.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

__all__ = ["default_folder", "disable", "enable"]


def user_folder(name: str) -> Path:
    """``$XDG_CACHE_HOME/jaxdraw/<name>`` (``~/.cache/jaxdraw/<name>``): where this user's runs keep
    what they can rebuild (compiled programs here, the pair law's library in native_pairs)."""
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "jaxdraw" / name


def default_folder() -> Path:
    """The cache folder this user's runs share (see the module docstring)."""
    if os.environ.get("JAXDRAW_CACHE_DIR"):
        return Path(os.environ["JAXDRAW_CACHE_DIR"])
    return user_folder("xla")


# Every compile counts: a step compiles in seconds, a small helper in less.
_SETTINGS = {"jax_persistent_cache_min_compile_time_secs": 0.0, "jax_persistent_cache_min_entry_size_bytes": 0}


def enable(folder: Optional[Path] = None) -> Path:
    """Turn on the persistent compilation cache in ``folder`` (default: :func:`default_folder`).

    Through JAX's environment variables, which it reads when it is imported
    (so that a command's start-up and its input errors do not wait seconds
    for JAX) and which the processes this one starts inherit (a pool's
    workers, a notebook's kernel); where JAX is imported already, through its
    configuration as well."""
    folder = Path(folder) if folder is not None else default_folder()
    settings = {"jax_compilation_cache_dir": str(folder), **_SETTINGS}
    for name, value in settings.items():
        os.environ[name.upper()] = str(value)
    _configure(settings)
    return folder


def _configure(settings: dict) -> None:
    """Where JAX is imported already: set ``settings`` in its configuration, and forget the cache it
    opened (JAX opens it once, at the first compile after it is set), so that a change of folder, or
    turning it off, holds after this process has compiled."""
    import sys

    jax = sys.modules.get("jax")
    if jax is None or not hasattr(jax, "config"):
        return
    from jax.experimental.compilation_cache import compilation_cache

    for name, value in settings.items():
        jax.config.update(name, value)
    compilation_cache.reset_cache()


def disable() -> None:
    """Turn the persistent cache off in this process and in those it starts (``--no-cache``), even where
    a parent process turned it on: its environment variables are inherited, and JAX reads them."""
    os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
    _configure({"jax_compilation_cache_dir": None})
