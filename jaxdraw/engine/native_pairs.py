"""The disk-pair contact law as one compiled loop on the CPU (``native/pair_law.cc``, called through XLA's FFI).

XLA's CPU backend compiles the pair law of :func:`jaxdraw.engine.interactions.pair_contact_law` and the
sums onto the disks into some eighty loops and scatters, each a pass over the pair list with its own
gathers; the hand-written loop makes one pass for the law and one for the sums, in two pieces of the
list, split over XLA's intra-op threads (benchmarks/README.md has the measurements). It is the same law,
entry by entry: the history it stores and the forces it sums agree with the jax.numpy law to rounding
(``tests/test_native_pairs.py``), and every disk's forces are summed in the same order (each piece in
the list's order) whatever the number of threads, so a run does not depend on how the work was split.

Derivatives: the loop is the primal; its tangents (forward mode, and reverse mode by transposing them)
are those of the jax.numpy law at the same point (:func:`jax.custom_jvp`), so gradients through a step
are the same with either law.

Which law a step uses (``JAXDRAW_PAIR_LAW``, read when a model is built; ``Model.pair_law``):

* ``auto`` (the default): the loop where the step runs on the CPU and the library can be built (a C++17
  compiler, ``g++`` or ``$CXX``, and the FFI headers that jaxlib ships), else the jax.numpy law;
* ``native``: the loop, and an error where it cannot be built;
* ``xla``: the jax.numpy law everywhere (GPUs always use it).

The library is compiled once per source, jaxlib and compiler into ``$JAXDRAW_NATIVE_DIR`` (default
``$XDG_CACHE_HOME/jaxdraw/native``, ``~/.cache/jaxdraw/native``), which may be deleted at any time.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np

from jaxdraw.engine import compile_cache
from jaxdraw.engine.model import Model
from jaxdraw.engine.state import ContactList

__all__ = ["NativeBuildError", "available", "build_library", "law_in_use", "pair_forces", "uses_native"]

# The library's sources: the pair law (here) and the pair search (native_lists).
SOURCES = tuple(Path(__file__).parent / "native" / name for name in ("pair_law.cc", "pair_search.cc"))
# -march=native: the library is built on the machine that runs it, into a per-user folder.
_FLAGS = ("-O3", "-march=native", "-fno-math-errno", "-fno-trapping-math", "-std=c++17", "-shared", "-fPIC", "-w")
_TARGETS = {np.dtype(np.float32): "jaxdraw_pair_law_f32", np.dtype(np.float64): "jaxdraw_pair_law_f64"}
SEARCH_TARGETS = {np.dtype(np.float32): "jaxdraw_pair_search_f32", np.dtype(np.float64): "jaxdraw_pair_search_f64"}
# The most threads one call splits its work over (XLA's pool may lend fewer).
MAX_THREADS = 16


class NativeBuildError(RuntimeError):
    """The loop's library could not be built or loaded (``JAXDRAW_PAIR_LAW=native``)."""


def library_folder() -> Path:
    """Where the library is built: ``$JAXDRAW_NATIVE_DIR``, else the user's ``jaxdraw/native`` cache."""
    if os.environ.get("JAXDRAW_NATIVE_DIR"):
        return Path(os.environ["JAXDRAW_NATIVE_DIR"])
    return compile_cache.user_folder("native")


def _compiler() -> Optional[str]:
    return shutil.which(os.environ.get("CXX", "g++"))


def build_library(folder: Optional[Path] = None) -> Path:
    """Compile ``native/pair_law.cc`` and ``native/pair_search.cc`` into ``folder`` unless a library of the
    same sources, jaxlib and compiler is there already; returns its path. Raises :class:`NativeBuildError`."""
    import jaxlib

    compiler = _compiler()
    if compiler is None:
        raise NativeBuildError(f"no C++ compiler found ({os.environ.get('CXX', 'g++')} is not on PATH)")
    include = jax.ffi.include_dir()
    try:
        version = subprocess.run([compiler, "--version"], capture_output=True, text=True, timeout=60).stdout
    except (OSError, subprocess.SubprocessError) as err:
        raise NativeBuildError(f"{compiler} --version failed: {err}") from err
    key = hashlib.sha256()
    for part in (*(source.read_bytes() for source in SOURCES), jaxlib.__version__.encode(), version.encode(),
                 " ".join(_FLAGS).encode(), os.uname().machine.encode(), _cpu_model().encode()):
        key.update(part)
        key.update(b"\0")
    folder = Path(folder) if folder is not None else library_folder()
    lib = folder / f"pair_law-{key.hexdigest()[:16]}.so"
    if lib.exists():
        return lib
    folder.mkdir(parents=True, exist_ok=True)
    # Built beside its final name and moved there at once, so that processes building at the same time
    # (a pool's workers, pytest's) never load a half-written file.
    fd, tmp = tempfile.mkstemp(prefix=".pair_law-", suffix=".so", dir=folder)
    os.close(fd)
    cmd = [compiler, *_FLAGS, f"-I{include}", *map(str, SOURCES), "-o", tmp]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        if done.returncode != 0:
            raise NativeBuildError(f"{' '.join(cmd)} failed:\n{done.stderr[-2000:]}")
        os.replace(tmp, lib)
    except (OSError, subprocess.SubprocessError) as err:
        raise NativeBuildError(f"building {' and '.join(s.name for s in SOURCES)} failed: {err}") from err
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return lib


def _cpu_model() -> str:
    """The processor's name and instruction sets (Linux), which -march=native compiles for."""
    try:
        lines = Path("/proc/cpuinfo").read_text().split("\n\n")[0].splitlines()
    except OSError:
        return ""
    return "\n".join(line for line in lines if line.startswith(("model name", "flags")))


@functools.lru_cache(maxsize=None)
def _load() -> Optional[str]:
    """Build, load and register the library once per process: None, or why it is not there."""
    try:
        lib = ctypes.cdll.LoadLibrary(str(build_library()))
    except NativeBuildError as err:
        return str(err)
    except OSError as err:
        return f"loading the pair law's library failed: {err}"
    f32, f64 = np.dtype(np.float32), np.dtype(np.float64)
    for symbol, target in (("JaxdrawPairLawF32", _TARGETS[f32]), ("JaxdrawPairLawF64", _TARGETS[f64]),
                           ("JaxdrawPairSearchF32", SEARCH_TARGETS[f32]),
                           ("JaxdrawPairSearchF64", SEARCH_TARGETS[f64])):
        jax.ffi.register_ffi_target(target, jax.ffi.pycapsule(getattr(lib, symbol)), platform="cpu")
    return None


def available() -> Optional[str]:
    """None where the loop can run in this process, else the reason it cannot."""
    return _load()


def uses_native(model: Model) -> bool:
    """Whether a step of ``model`` traced now uses the loop (``model.pair_law``; module docstring)."""
    choice = model.pair_law
    if choice == "xla" or jax.default_backend() != "cpu":
        return False
    reason = available()
    if reason is not None:
        if choice == "native":
            raise NativeBuildError(f"JAXDRAW_PAIR_LAW=native, but {reason}")
        _warn_once(reason)
    return reason is None


def law_in_use(model: Model) -> str:
    """``"native"`` or ``"xla"``: the law a step of ``model`` traced now runs (for a run's summary)."""
    return "native" if uses_native(model) else "xla"


@functools.lru_cache(maxsize=None)
def _warn_once(reason: str) -> None:
    warnings.warn(f"the disk-pair law runs as jax.numpy, slower on the CPU than the compiled loop "
                  f"(benchmarks/README.md): {reason} (set JAXDRAW_PAIR_LAW=xla to choose it and silence this)",
                  RuntimeWarning, stacklevel=3)


def pair_forces(model: Model, table, state, mass, mass_per_r2, reference):
    """The loop's (force [N, 2], torque [N], new ContactList) of ``state.contacts``, as
    :func:`jaxdraw.engine.interactions.particle_interactions` returns them.

    reference: the jax.numpy law, ``reference(model, with_mass_per_r2, table, position, velocity,
    angular_velocity, radius, material, i, j, shear, rolling, mass, mass_per_r2 [1])`` returning (force,
    torque, new shear, new rolling); its derivatives are the loop's."""
    c = state.contacts
    dtype = state.position.dtype
    mpr2 = jnp.zeros((1,), dtype) if mass_per_r2 is None else jnp.reshape(mass_per_r2, (1,)).astype(dtype)
    force, torque, shear, rolling = _law(model, mass_per_r2 is not None, reference, table, state.position,
                                         state.velocity, state.angular_velocity, state.radius, state.material,
                                         c.i, c.j, c.shear, c.rolling, mass, mpr2)
    return force, torque, ContactList(c.i, c.j, shear, rolling)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0, 1, 2))
def _law(model, with_mpr2, reference, table, position, velocity, omega, radius, material, i, j, shear, rolling,
         mass, mpr2):
    dtype = np.dtype(position.dtype)
    n, p = radius.shape[0], i.shape[0]
    physics = model.physics
    stacked = jnp.stack([table.kn, table.ks, table.friction, table.rolling_resistance, table.normal_damping,
                         table.shear_damping]).astype(dtype)
    uniform = model.uniform_material
    # Scratch (pair_law.cc's file comment): the second piece's sums [N, 3] and the law's rows [P, 4].
    out = (jax.ShapeDtypeStruct((n, 2), dtype), jax.ShapeDtypeStruct((n,), dtype),
           jax.ShapeDtypeStruct((p,), dtype), jax.ShapeDtypeStruct((p,), dtype),
           jax.ShapeDtypeStruct((n, 3), dtype), jax.ShapeDtypeStruct((p, 4), dtype))
    # The new histories are written over the old (shear, rolling: arguments 10, 11), entry by entry, so
    # that a loop carrying them needs no copy of them per step.
    call = jax.ffi.ffi_call(_TARGETS[dtype], out, vmap_method="sequential", input_output_aliases={10: 2, 11: 3})
    force, torque, new_shear, new_rolling, _, _ = call(
        position, velocity, omega, radius, mass.astype(dtype), mpr2, material.astype(jnp.int32), stacked,
        i.astype(jnp.int32), j.astype(jnp.int32), shear, rolling,
        dt=float(model.dt), n_materials=np.int64(model.n_materials),
        uniform_index=np.int64(-1 if uniform is None else uniform * model.n_materials + uniform),
        rolling=bool(physics.rolling), normal_dashpot=bool(physics.normal_dashpot),
        shear_dashpot=bool(physics.shear_dashpot), mass_per_r2_given=bool(with_mpr2),
        max_threads=np.int64(MAX_THREADS))
    return force, torque, new_shear, new_rolling


@_law.defjvp
def _law_jvp(model, with_mpr2, reference, primals, tangents):
    out = _law(model, with_mpr2, reference, *primals)
    _, tangent_out = jax.jvp(functools.partial(reference, model, with_mpr2), primals, tangents)
    return out, tangent_out
