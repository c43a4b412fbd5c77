"""An ensemble of draws: many members that differ in parameters and seeds, run side by side.

A :class:`Member` is one draw: a scene (``quick`` or ``paper``, see
:data:`jaxdraw.draw.scenes.SETUPS`, or an explicit
:class:`~jaxdraw.draw.scenes.DrawSetup`), ``changes`` to numeric fields of
that setup, and a seed. :func:`run_member` runs it (stages 1-4, then every
draw, :class:`jaxdraw.draw.run.DrawRun`) and writes its results folder
(:func:`jaxdraw.draw.output.write_all`, figures off by default) with a
``member.json``: the member's parameters, seed, key, status, error, wall
seconds and headline numbers (draws, total mass, the draw and mass at which
the column reaches the top, and each draw's column height against the mass
drawn, the run's Table 6).

:func:`run_ensemble` runs a list of members and returns their records, in
order. Members run in a local pool of worker processes (one per core, JAX
in each, started with "spawn": JAX and fork do not mix) or, given
``scheduler``, on a Dask distributed cluster (imported only then; see
docs/ensemble.md for a Slurm or PBS cluster through dask-jobqueue). Each
member writes ``OUT/member-<key>/``; the key (:func:`member_key`) hashes the
member's full setup after its changes, its seed and the source files of
:mod:`jaxdraw` and of this module, so a member finished by an earlier call
is not rerun (its record comes back with status ``cached``) and an
interrupted ensemble resumes where it stopped. A member that raises is
recorded (status ``failed``, the error's text) and the others go on; one
whose changes are wrong is refused before anything runs (status
``rejected``; :func:`member_setup` says why in words). Failed members run
again on the next call.

Masses [kg] per the disks' thickness, heights [m], times [s].
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import re
import time
import traceback
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Mapping, Optional, Sequence, Union

from calibration import executors
from jaxdraw.draw import files, scenes
from jaxdraw.draw.scenes import DrawSetup

__all__ = [
    "SCHEMA",
    "MEMBER_FILE",
    "ENSEMBLE_FILE",
    "NUMERIC_FIELDS",
    "PARAMETERS",
    "MemberError",
    "Member",
    "member_setup",
    "grid",
    "member_key",
    "code_version",
    "member_folder",
    "run_member",
    "run_ensemble",
]

SCHEMA = 1
MEMBER_FILE = "member.json"
ENSEMBLE_FILE = "ensemble.json"
_FOLDER = re.compile(r"member-[0-9a-f]{16}")

# The setup's fields a member may change, and their kind: numbers only. The
# outline, the material tables, the precision and the scene's name are
# structure, the seed is the member's own.
NUMERIC_FIELDS = {f.name: ("int" if f.type == "int" else "float") for f in dataclasses.fields(DrawSetup)
                  if f.type in ("float", "int", "Optional[float]") and f.name != "seed"}
# Everything a member may change: those fields, and the numbers of the
# material tables by name (scenes.MATERIAL_PARAMETERS, 'ore.friction', and the
# aliases 'friction' and 'rolling_resistance' of the ore's, Table 2).
PARAMETERS = {**NUMERIC_FIELDS, **{name: "float" for name in (*scenes.MATERIAL_PARAMETERS, *scenes.PARAMETER_ALIASES)}}


class MemberError(ValueError):
    """A member that cannot run: an unknown field, a value that is not a number, a setup out of range."""


@dataclasses.dataclass(frozen=True)
class Member:
    """One draw of an ensemble.

    scene: a name of :data:`jaxdraw.draw.scenes.SETUPS` ('quick', 'paper') or
      a :class:`~jaxdraw.draw.scenes.DrawSetup` (picklable, so worker
      processes see exactly it).
    changes: {name of :data:`PARAMETERS`: number} (a field of DrawSetup or a
      material number such as 'ore.rolling_resistance'), applied to the scene's setup; kept
      as sorted (name, value) pairs so that a member is hashable.
    seed: the setup's seed (packing, filling).
    """

    scene: Union[str, DrawSetup] = "quick"
    changes: Any = ()
    seed: int = 0

    def __post_init__(self):
        pairs = self.changes.items() if isinstance(self.changes, Mapping) else self.changes
        object.__setattr__(self, "changes", tuple(sorted((str(k), v) for k, v in pairs)))

    @property
    def scene_name(self) -> str:
        return self.scene if isinstance(self.scene, str) else self.scene.name

    def params(self) -> dict:
        """The changes as a dict."""
        return dict(self.changes)

    def describe(self) -> dict:
        """Scene, changes and seed, as member.json and the records give them."""
        return dict(scene=self.scene_name, changes=self.params(), seed=self.seed)


def _number(name: str, kind: str, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MemberError(f"{name} must be a number, got {value!r}")
    if kind == "int":
        if isinstance(value, float) and not value.is_integer():
            raise MemberError(f"{name} must be a whole number, got {value!r}")
        return int(value)
    if math.isnan(value):
        raise MemberError(f"{name} must be a number, got nan")
    return float(value)


def member_setup(member: Member) -> DrawSetup:
    """The member's DrawSetup: its scene with its changes and seed.

    Raises :class:`MemberError` in words for an unknown scene or field, a
    value that is not a number, a seed that is not an integer, or a setup
    that DrawSetup refuses.
    """
    if isinstance(member.seed, bool) or not isinstance(member.seed, int) or member.seed < 0:
        raise MemberError(f"the seed must be a non-negative integer, got {member.seed!r}")
    changes = {}
    for name, value in member.changes:
        if name not in PARAMETERS:
            if name == "seed" or name in {f.name for f in dataclasses.fields(DrawSetup)}:
                why = "the member's own seed" if name == "seed" else "not a number the setup takes"
                raise MemberError(f"cannot change {name!r}: {why}. Numeric fields: "
                                  f"{', '.join(sorted(NUMERIC_FIELDS))}, and material numbers such as "
                                  "ore.rolling_resistance")
            raise MemberError(f"cannot change {scenes.unknown_parameter(name)}")
        changes[name] = _number(name, PARAMETERS[name], value)
    try:
        if isinstance(member.scene, DrawSetup):
            return member.scene.replace(**changes, seed=member.seed)
        if member.scene not in scenes.SETUPS:
            raise MemberError(f"unknown scene {member.scene!r}; choose one of {', '.join(scenes.SETUPS)}")
        return scenes.setup(member.scene, **changes, seed=member.seed)
    except MemberError:
        raise
    except (ValueError, TypeError) as err:
        raise MemberError(str(err)) from None


@lru_cache(maxsize=1)
def code_version() -> str:
    """A hash of the source files of :mod:`jaxdraw` and of this module: what a member's numbers depend on."""
    import jaxdraw

    root = Path(jaxdraw.__file__).resolve().parent
    sources = [(p.relative_to(root.parent).as_posix(), p) for p in sorted(root.rglob("*.py"))]
    h = hashlib.sha256()
    for name, path in sources + [("calibration/ensemble.py", Path(__file__))]:
        h.update(name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def _key(setup: DrawSetup) -> str:
    fields = json.loads(files.json_text(dataclasses.asdict(setup), indent=None))
    text = json.dumps(dict(setup=fields, seed=setup.seed, code=code_version()), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def member_key(member: Member) -> str:
    """The member's cache key: a hash of its setup's fields after the changes, its seed and :func:`code_version`."""
    return _key(member_setup(member))


def member_folder(out: Path, key: str) -> Path:
    """The results folder of the member with ``key`` in the ensemble folder ``out``."""
    return Path(out) / f"member-{key[:16]}"


def grid(scene: Union[str, DrawSetup], values: Mapping[str, Sequence], seeds: Sequence[int]) -> list[Member]:
    """The members of every combination of ``values`` ({field: [value, ...]}) and seed.

    In the order of :func:`itertools.product` over the fields as given, then
    the seeds: the seeds of one parameter set are neighbours.
    """
    names = list(values)
    return [Member(scene, dict(zip(names, combo)), seed)
            for combo in itertools.product(*(values[n] for n in names)) for seed in seeds]


# --------------------------------------------------------------------------
# One member


def _headline(run, summary: dict) -> dict:
    cmp = summary["paper"]
    return dict(
        draws=cmp["draws"], total_mass=cmp["total_mass"], top_draw=cmp["top_draw"], top_mass=cmp["top_mass"],
        stopped=run.stopped, hangup_mass=run.hangup_mass,
        table_6=[dict(draw=r.draw, accumulated_mass=r.accumulated_mass, column_height=r.column_height)
                 for r in run.records])


def _ready(folder: Path) -> None:
    """Make a member's folder ready: only its own files may be there, and they go."""
    files.refuse_foreign(folder, files.OUR_FILES + (MEMBER_FILE,), "a member's")
    (folder / MEMBER_FILE).unlink(missing_ok=True)
    files.prepare_folder(folder, resume=False)


def _run(member: Member, setup: DrawSetup, key: str, folder: Path, figures: bool, cache: Optional[bool] = None) -> dict:
    from jaxdraw.draw import output
    from jaxdraw.draw.run import DrawRun
    from jaxdraw.engine import compile_cache

    if cache is not None:
        compile_cache.enable() if cache else compile_cache.disable()
    t0 = time.perf_counter()
    folder = Path(folder)
    record = dict(schema=SCHEMA, **member.describe(), key=key, code_version=code_version(), status="done",
                  error=None, wall_seconds=None, results=None)
    try:
        _ready(folder)
        run = DrawRun(setup)
        run.prepare()
        for _ in run.draws():
            pass
        summary = output.write_all(run, folder, figures=figures, gif=figures)
        record["results"] = _headline(run, summary)
    except Exception as err:  # a failed member must not sink the others
        record.update(status="failed", error=f"{type(err).__name__}: {err}", traceback=traceback.format_exc())
    record["wall_seconds"] = time.perf_counter() - t0
    if folder.is_dir():
        files.write_atomic(folder / MEMBER_FILE, files.json_text(record))
    return record


def run_member(member: Member, folder: Path, *, figures: bool = False, cache: Optional[bool] = None) -> dict:
    """Run one member in this process and write its results to ``folder``; returns its record.

    The record (also ``folder/member.json``): schema, scene, changes, seed,
    key, code_version, status ('done' or 'failed'), error (the error's text
    or None), wall_seconds and results (draws, total_mass, top_draw,
    top_mass, stopped, hangup_mass, table_6: [{draw, accumulated_mass,
    column_height}] per draw), None where the member failed. An invalid
    member raises :class:`MemberError` before anything runs. cache: True
    turns JAX's persistent compilation cache on in this process, False off
    (even where a parent process turned it on), None leaves it as it is
    (see run_ensemble).
    """
    setup = member_setup(member)
    return _run(member, setup, _key(setup), Path(folder), figures, cache)


# --------------------------------------------------------------------------
# Many members


def _cached(folder: Path, key: str) -> Optional[dict]:
    try:
        record = json.loads((folder / MEMBER_FILE).read_text())
    except (OSError, ValueError):
        return None
    if record.get("status") != "done" or record.get("key") != key:
        return None
    return record


def _prepare_out(out: Path) -> None:
    """The ensemble's folder: absent, or holding only members' folders, its own files and hidden files."""
    out = Path(out)
    if out.exists():
        if not out.is_dir():
            raise FileExistsError(f"{out} exists and is not a folder")
        others = sorted(p.name for p in out.iterdir() if not p.name.startswith(".")
                        and p.name != ENSEMBLE_FILE and not (_FOLDER.fullmatch(p.name) and p.is_dir()))
        if others:
            shown = ", ".join(others[:5]) + (", ..." if len(others) > 5 else "")
            raise FileExistsError(f"{out} holds files that are not an ensemble's ({shown}); nothing was "
                                  "changed: choose another --out")
    files.check_writable(out)
    out.mkdir(parents=True, exist_ok=True)


class _Progress:
    """Counts over members for ``on_progress``, with a time left from the members run so far."""

    def __init__(self, total: int, on_progress):
        self.total, self.workers, self.on_progress = total, 0, on_progress
        self.t0 = time.perf_counter()
        self.done = self.cached = self.failed = 0
        self.seconds: list[float] = []

    def record(self, rec: dict) -> None:
        status = rec["status"]
        self.done += status in ("done", "cached")
        self.cached += status == "cached"
        self.failed += status in ("failed", "rejected")
        if status == "done" and rec.get("wall_seconds") is not None:
            self.seconds.append(rec["wall_seconds"])

    def report(self, last: Optional[dict]) -> None:
        if self.on_progress is None:
            return
        unfinished = self.total - self.done - self.failed
        running = min(self.workers, unfinished)
        left = (sum(self.seconds) / len(self.seconds) * math.ceil(unfinished / max(1, self.workers))
                if self.seconds and unfinished else (0.0 if not unfinished else None))
        self.on_progress(dict(total=self.total, done=self.done, cached=self.cached, failed=self.failed,
                              running=running, waiting=unfinished - running,
                              elapsed_seconds=time.perf_counter() - self.t0, seconds_left=left, last=last))


def _failed_run(job, err: BaseException) -> dict:
    """The record of a member whose worker failed it (a worker that died, a cluster that lost it)."""
    member, _, key, _, *_ = job
    return dict(schema=SCHEMA, **member.describe(), key=key, code_version=code_version(), status="failed",
                error=f"{type(err).__name__}: {err} (raised by the worker, not by the member)", wall_seconds=None,
                results=None)


def run_ensemble(members: Sequence[Member], out: Path, workers: Optional[int] = None,
                 scheduler=None, on_progress: Optional[Callable[[dict], None]] = None, *,
                 figures: bool = False, cache: bool = True, pool: Optional[executors.LocalPool] = None) -> list[dict]:
    """Run every member, each in its own folder ``out/member-<key>/``; returns their records in order.

    workers: processes of the local pool (default one per core, at most one
      per member to run). scheduler: a Dask scheduler's address
      ('tcp://HOST:PORT'), a cluster object (a dask-jobqueue SLURMCluster,
      a LocalCluster) or a ``dask.distributed.Client``; the members then run
      on its workers, which must see ``out``. pool: an open
      :class:`calibration.executors.LocalPool`, whose processes (and what
      they compiled) outlive this call: a calibration's ensembles share one.
      The three are exclusive.
    on_progress(info): after the cache is read and after each member, with
      total, done (of which cached), failed, running, waiting,
      elapsed_seconds, seconds_left (None until a member has run) and last
      (the record that just finished, or None).
    figures: each member's figures too (off: they take longer than a small draw).
    cache: the workers use JAX's persistent compilation cache
      (:mod:`jaxdraw.engine.compile_cache`), so that members of the same
      shapes compile once; False: they do not, even where this process has
      it on.

    Each record is :func:`run_member`'s, with status 'done', 'cached' (an
    earlier call ran it), 'failed' (its error's text in ``error``) or
    'rejected' (an invalid member, which runs nowhere); and ``folder``.
    ``out/ensemble.json`` holds them all. ``out`` may hold only members'
    folders, ensemble.json and hidden files; anything else is refused with
    FileExistsError before anything runs.
    """
    if scheduler is not None and workers is not None:
        raise ValueError("workers sizes the local pool; a Dask cluster has its own workers: give one of the two")
    if pool is not None and (scheduler is not None or workers is not None):
        raise ValueError("a pool has its own workers: give the pool, workers or a scheduler, one of the three")
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    out = Path(out)
    _prepare_out(out)
    t0 = time.perf_counter()
    records: list[Optional[dict]] = [None] * len(members)
    first = {}
    todo, repeats = {}, {}  # index -> (member, setup, key, folder); first index -> later ones with its key
    for i, m in enumerate(members):
        try:
            setup = member_setup(m)
        except MemberError as err:
            records[i] = dict(schema=SCHEMA, **m.describe(), key=None, status="rejected", error=str(err),
                              wall_seconds=None, results=None, folder=None)
            continue
        key = _key(setup)
        folder = member_folder(out, key)
        cached = _cached(folder, key)
        if cached is not None:
            records[i] = dict(cached, **m.describe(), status="cached", folder=str(folder))
        elif key in first:
            repeats[first[key]].append(i)  # the same member twice runs once
        else:
            first[key] = i
            repeats[i] = []
            todo[i] = (m, setup, key, folder, figures, cache)

    progress = _Progress(len(members), on_progress)
    for rec in records:
        if rec is not None:
            progress.record(rec)

    def started(n):
        progress.workers = n
        progress.report(None)

    def done(i, rec, error):
        if error is not None:
            rec = _failed_run(todo[i], error)
        for j in [i] + repeats[i]:
            records[j] = dict(rec, **members[j].describe(), folder=str(todo[i][3]))
            progress.record(records[j])
        progress.report(records[i])

    if not todo:
        started(0)
    elif pool is not None:
        pool.run(_run, todo, done, started)
    elif scheduler is None:
        executors.run_local(_run, todo, done, started, workers=min(workers or executors.cores(), len(todo)))
    else:
        executors.run_dask(_run, todo, done, started, scheduler=scheduler)
    summary = dict(schema=SCHEMA, code_version=code_version(), scheduler=None if scheduler is None else str(scheduler),
                   workers=progress.workers, wall_seconds=time.perf_counter() - t0,
                   members=[{k: v for k, v in r.items() if k != "traceback"} for r in records])
    files.write_atomic(out / ENSEMBLE_FILE, files.json_text(summary))
    return records
