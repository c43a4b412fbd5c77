"""What the benchmark scripts in this folder say about the machine they ran on.

One place for the CPU model (``/proc/cpuinfo``), core counts, load average,
versions and the checkout's commit, shared by ``box2d.py``,
``work_precision.py`` and ``gradient_horizon.py``. Each script formats these
into its own report footer.

The scripts run as ``python benchmarks/<script>.py`` and import this module as
``machine`` after putting this folder on ``sys.path`` themselves, so it works
from any working directory (and when a script is imported as a module). It imports nothing heavy:
jax's version comes from the package metadata unless jax is already imported.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import platform
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent


def cpu_model() -> str | None:
    """The first ``model name`` of /proc/cpuinfo, or None where there is none."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def usable_cores() -> int | None:
    """Cores this process may run on (its affinity mask), else os.cpu_count()."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count()


def cpu_count() -> int | None:
    """All logical cores of the machine (os.cpu_count())."""
    return os.cpu_count()


def load_average() -> tuple[float, float, float]:
    """The 1-, 5- and 15-minute load averages; NaNs where the OS has none."""
    try:
        return os.getloadavg()
    except (OSError, AttributeError):
        return (math.nan,) * 3


def now() -> str:
    """Local time with its offset, to the second (ISO 8601)."""
    return _dt.datetime.now().astimezone().isoformat(timespec="seconds")


def jax_version() -> str | None:
    """jax's version: the imported module's if jax is loaded, else the installed package's, else None.
    Never imports jax (that would cost start-up time for nothing)."""
    jax = sys.modules.get("jax")
    if jax is not None and getattr(jax, "__version__", None):
        return jax.__version__
    try:
        from importlib.metadata import version

        return version("jax")
    except Exception:  # noqa: BLE001 - jax missing is reported, not fatal
        return None


def git_source(repo: Path | str = REPO) -> str:
    """``<short HEAD>`` of the checkout, with `` + uncommitted changes`` if tracked files differ; else "unknown"."""
    try:
        head = subprocess.run(["git", "-C", str(repo), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + (" + uncommitted changes" if dirty else "")


def describe() -> dict:
    """All of the above in one dict (JSON-ready)."""
    return dict(
        date=now(),
        machine=platform.machine(),  # = uname -m
        cpu_model=cpu_model(),
        processor=platform.processor(),
        cores=usable_cores(),
        cpu_count=cpu_count(),
        load_average=list(load_average()),
        python=platform.python_version(),
        jax=jax_version(),
        system=platform.system(),
        release=platform.release(),
    )
