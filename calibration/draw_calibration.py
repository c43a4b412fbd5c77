"""`calibrate draw` as a library: a scene, names to fit, reference data and a method, to a fit.

:func:`calibrate` reads the reference (``against``: ``'paper'``, a CSV
file, or ``'twin:NAME=VALUE,...'``, data the DEM makes at those values),
builds the :class:`~calibration.draw_fit.Problem` and runs the method. Every
member, the twin's included, runs in ``out / MEMBERS``, so a second call
with the same arguments reruns nothing. :func:`setup_from_json` reads a
setup file (``--setup FILE.json``). No other I/O: the command writes the files.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import operator
from pathlib import Path
from typing import Optional, Sequence, Union

from calibration import draw_fit, draw_gradient, draw_objectives, draw_params, ensemble, executors
from calibration.lm import CalibrationInputError
from jaxdraw.draw import scenes
from jaxdraw.draw.geometry import ModelOutline
from jaxdraw.draw.scenes import DrawSetup

__all__ = ["MEMBERS", "TWIN_SEED_OFFSET", "METHODS", "EVERY_DRAW", "parse_twin", "setup_from_json",
           "read_setup_file", "apply_setup_file", "member_changes", "calibrate"]

MEMBERS = "members"
# The twin's data run with seeds this far from the fit's: data and model share no packing.
TWIN_SEED_OFFSET = 1000
METHODS = ("lm", "sweep", "gradient")
# A calibration's members run every draw by default: min_draw_mass = 0 turns
# off the draw's end rule (a draw that flowed less ends the member). A member
# that ends early gives no numbers for the draws after it, and its point's
# mean is then the other seeds' alone (measured on the quick scene against
# the paper's tables, docs/calibrate_draw.md: the LM's best point had rested
# on one seed of two).
EVERY_DRAW = 0.0


def parse_twin(text: str) -> dict:
    """'twin:NAME=VALUE,NAME=VALUE' -> {NAME: VALUE}."""
    body = text[len("twin:"):]
    out = {}
    for part in filter(None, (p.strip() for p in body.split(","))):
        name, eq, value = part.partition("=")
        try:
            if not (eq and name.strip()):
                raise ValueError
            out[name.strip()] = float(value)
        except ValueError:
            raise CalibrationInputError(f"--against twin: takes NAME=VALUE pairs, e.g. "
                                        f"twin:rolling_resistance=0.2,bond_modulus=2e7; got {part!r}") from None
    if not out:
        raise CalibrationInputError("--against twin: needs at least one NAME=VALUE (the truth to recover)")
    return out


def setup_from_json(path, base: DrawSetup) -> DrawSetup:
    """``base`` with the changes of a JSON file: an object of DrawSetup fields (``outline``
    an object of ModelOutline fields that replace those of the base outline) and material numbers by name ('ore.friction')."""
    return apply_setup_file(read_setup_file(path), base, path)


def read_setup_file(path) -> dict:
    """The JSON object of a setup file, or a CalibrationInputError in words."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CalibrationInputError(f"{path}: cannot read a setup file: {err}") from None
    if not isinstance(data, dict):
        raise CalibrationInputError(f"{path}: a setup file holds one JSON object of setup fields")
    return data


def apply_setup_file(data: dict, base: DrawSetup, path) -> DrawSetup:
    """``base`` with the changes of a setup file's object ``data`` (:func:`setup_from_json`);
    errors name ``path``."""
    changes = dict(data)
    try:
        if "outline" in changes:
            o = changes["outline"]
            known = {f.name for f in dataclasses.fields(ModelOutline)}
            stray = sorted(set(o) - known) if isinstance(o, dict) else ["(not an object)"]
            if stray:
                raise ValueError(f"outline: unknown key(s) {', '.join(stray)}; ModelOutline has {', '.join(sorted(known))}")
            changes["outline"] = dataclasses.replace(base.outline, **o)
        if "tables" in changes:
            raise ValueError("tables cannot be given whole: change their numbers by name, e.g. \"ore.friction\"")
        return base.replace(**changes)
    except (ValueError, TypeError) as err:
        raise CalibrationInputError(f"{path}: {err}") from None


def member_changes(max_draws: Optional[int] = None, min_draw_mass: Optional[float] = EVERY_DRAW) -> dict:
    """The changes every member of a calibration takes: {'max_draws': N} where
    given, and {'min_draw_mass': kg} unless it is None (the scene's own end
    rule). Refuses in words a count below 1 or a mass that is negative or not
    a number."""
    changes = {}
    if max_draws is not None:
        try:
            count = None if isinstance(max_draws, bool) else operator.index(max_draws)
        except TypeError:
            count = None
        if count is None or count < 1:
            raise CalibrationInputError(f"max_draws must be a whole number of draws, 1 or more; got {max_draws!r}")
        changes["max_draws"] = count
    if min_draw_mass is not None:
        ok = isinstance(min_draw_mass, (int, float)) and not isinstance(min_draw_mass, bool)
        if not ok or not math.isfinite(min_draw_mass) or min_draw_mass < 0:
            raise CalibrationInputError(f"min_draw_mass must be a mass of 0 kg or more (0: every member runs all "
                                        f"its draws), or None for the scene's own; got {min_draw_mass!r}")
        changes["min_draw_mass"] = float(min_draw_mass)
    return changes


def _twin(truth: dict, base: DrawSetup, changes: dict, seeds: Sequence[int], out: Path, runner: dict,
          on_progress, kinds: Sequence[str]) -> list:
    """The twin's targets, made by the DEM at ``truth`` with the data's own ``seeds``."""
    for name in truth:
        draw_params.parameter(name, base)  # a name the data can be made at
    members = [ensemble.Member(base, {**changes, **truth}, s) for s in seeds]
    records = ensemble.run_ensemble(members, out, on_progress=on_progress, **runner)
    failed = [r for r in records if r["status"] not in ("done", "cached")]
    if failed:
        raise CalibrationInputError(f"the twin's member at seed {failed[0]['seed']} failed: {failed[0]['error']}")
    obs = [draw_objectives.observables(r) for r in records]
    return draw_objectives.twin_targets(obs, base.replace(**changes, **truth), kinds=kinds)


def calibrate(scene: Union[str, DrawSetup], fit: Sequence[str], against: str, out: Path, *,
              method: str = "lm", seeds: Sequence[int] = (0, 1), max_draws: Optional[int] = None,
              bounds: Optional[dict] = None, start: Optional[dict] = None, targets: Optional[Sequence[str]] = None,
              workers: Optional[int] = None, scheduler=None, points: int = 5, step: float = 0.1,
              iterations: int = 8, central: bool = False, surface: bool = True,
              twin_seeds: Optional[Sequence[int]] = None, min_draw_mass: Optional[float] = EVERY_DRAW,
              on_progress=None):
    """Fit ``fit`` (names) of ``scene`` to ``against``; returns (DrawFit, Problem).

    twin_seeds: the seeds of a twin's data (default each fit seed +
    :data:`TWIN_SEED_OFFSET`); other seeds give another realisation of the
    same data, as a benchmark of a method's precision needs.

    max_draws: every member's (the twin's too); min_draw_mass: every
    member's end rule [kg] (:func:`member_changes`; default 0, every member
    runs all its draws; None keeps the scene's own); start: {name: value} of the
    LM's start (default the scene's values, onto the bounds); targets: the
    paper's kinds (default relative_height and boundary; see
    :func:`calibration.draw_objectives.paper_targets`), or a twin's
    (:data:`calibration.draw_objectives.TWIN_KINDS`; default what the fitted
    names move, :func:`calibration.draw_objectives.twin_kinds`). The rest as
    :func:`calibration.draw_fit.fit_lm` and :func:`calibration.draw_fit.sweep` take them.
    Without a scheduler, every ensemble of the fit (the twin's data, each
    point the method asks for) runs on one pool of ``workers`` processes
    (default one per core), started once.
    """
    changes = member_changes(max_draws, min_draw_mass)
    if scheduler is not None:
        runner, pool = dict(scheduler=scheduler, workers=workers), contextlib.nullcontext()
    else:
        pool = executors.LocalPool(executors.cores() if workers is None else workers)
        runner = dict(pool=pool)
    with pool:
        return _calibrate(scene, fit, against, out, runner, method=method, seeds=seeds, changes=changes,
                          bounds=bounds, start=start, targets=targets, points=points, step=step,
                          iterations=iterations, central=central, surface=surface, twin_seeds=twin_seeds,
                          on_progress=on_progress)


def _calibrate(scene, fit, against, out, runner: dict, *, method, seeds, changes, bounds, start, targets,
               points, step, iterations, central, surface, twin_seeds, on_progress):
    if method not in METHODS:
        raise CalibrationInputError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if method == "gradient":
        raise CalibrationInputError(draw_gradient.refusal(list(fit)))
    if twin_seeds is not None and not against.startswith("twin:"):
        raise CalibrationInputError(f"twin_seeds are the seeds of a twin's data; against {against!r} makes none")
    if isinstance(scene, str):
        if scene not in scenes.SETUPS:
            raise CalibrationInputError(f"unknown scene {scene!r}; choose one of {', '.join(scenes.SETUPS)}")
        base = scenes.setup(scene)
    else:
        base = scene
    params = draw_params.parameters(list(fit), base, bounds)
    members = Path(out) / MEMBERS
    if against == "paper":
        chosen = draw_objectives.paper_targets(base, targets or ("relative_height", "boundary"))
    elif against.startswith("twin:"):
        kinds = tuple(targets) if targets else draw_objectives.twin_kinds(fit)
        stray = [k for k in kinds if k not in draw_objectives.TWIN_KINDS]
        if stray:
            raise CalibrationInputError(f"a twin experiment compares {', '.join(draw_objectives.TWIN_KINDS)}; "
                                        f"got {', '.join(stray)}")
        data_seeds = [s + TWIN_SEED_OFFSET for s in seeds]
        if twin_seeds is not None:
            data_seeds = [int(s) for s in twin_seeds]
            if len(data_seeds) < 2 or set(data_seeds) & set(seeds):
                raise CalibrationInputError("a twin's data need two or more seeds of their own, none a fit seed's; "
                                            f"got {data_seeds} beside the fit's {list(seeds)}")
        chosen = _twin(parse_twin(against), base, changes, data_seeds, members, runner, on_progress, kinds)
    else:
        if targets:
            raise CalibrationInputError("--targets picks among the paper's tables; a CSV file is one target")
        chosen = draw_objectives.csv_targets(against, base)
    problem = draw_fit.Problem(base, tuple(params), tuple(chosen), tuple(seeds), members,
                               tuple(changes.items()), runner.get("workers"), runner.get("scheduler"),
                               runner.get("pool"))
    if method == "sweep":
        return draw_fit.sweep(problem, points, on_progress=on_progress), problem
    start = dict(start or {})
    stray = sorted(set(start) - set(fit))
    if stray:
        raise CalibrationInputError(f"a start for {', '.join(stray)}, which is not fitted")
    values = {p.name: start.get(p.name, base.value(p.name)) for p in params}
    for p in params:
        v = values[p.name]
        if not (isinstance(v, (int, float)) and math.isfinite(v)):
            raise CalibrationInputError(f"the start of {p.name} must be a number, got {v!r}")
        values[p.name] = min(max(float(v), p.low), p.high)
    return draw_fit.fit_lm(problem, values, step=step, max_iterations=iterations, central=central,
                           surface=surface, on_progress=on_progress), problem
