"""What a calibration of the draw compares: a member's results against reference data.

A member of an ensemble (:mod:`calibration.ensemble`) is one draw; its
:class:`Observables` are read from its results folder (``draws.csv``,
``column_boundary.csv``, ``summary.json``, through :mod:`calibration.results`)
and its ``member.json``. A :class:`Target` is one kind of reference data, and
maps a member's observables onto a vector [k] of numbers to set beside its
reference values [k]:

- ``height``: the column's height [m] at the reference's accumulated masses
  [kg] (Table 6, or a user's ``mass,height`` CSV); the member's curve, with
  (0, 0) at its start, is interpolated linearly and held at its last height
  beyond its last draw (a draw that stopped does not grow);
- ``relative_height``: Table 6 in the relative form of docs/draw.md and
  :func:`jaxdraw.draw.comparison.paper_comparison`: height over the model's
  height at mass over the mass at which the column reaches the top;
- ``draw_mass``: the accumulated mass [kg] after draw k (Table 6's mass column
  by draw number; twin experiments and CSVs with a ``draw`` column);
- ``barrier_sag``: how far the lowest point of the barrier's centre line lies
  below its mean height at the start of the draw, after draw k [m]
  (``draws.csv``'s ``barrier_sag``, :class:`jaxdraw.draw.records.DrawRecord`):
  what the bond modulus moves (docs/calibrate_draw.md measured it; the
  paper prints no such table, so twin experiments and fits to a run);
- ``top_mass``: the mass at which the column reaches the top [kg];
- ``boundary``: the column's half-width at given heights above the drawpoint
  level when the column is ``column_height`` tall (Table 5; ``relative``:
  both over the model's height).

The weights of the least squares (:func:`scatter_sigma`) come from the
scatter between seeds: members at the same parameters and different seeds.
A member whose results cannot give a target's numbers (the column never
reaches the top for a relative target) gives NaN there, and the fit says so.

Lengths [m], masses [kg] per the disks' thickness.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from calibration import results as draw_results
from calibration import userdata
from calibration.lm import CalibrationInputError
from jaxdraw.draw import paper

__all__ = ["KINDS", "TWIN_KINDS", "TWIN_DEFAULTS", "Observables", "Target", "observables", "member_vector",
           "paper_targets", "csv_targets", "twin_kinds", "twin_targets", "seed_covariance",
           "correlation", "scatter_covariance", "scatter_sigma"]

KINDS = ("height", "relative_height", "draw_mass", "top_mass", "boundary", "barrier_sag")
# What a twin experiment can compare (its data are the DEM's own draws).
TWIN_KINDS = ("height", "draw_mass", "barrier_sag")
# The twin's kinds by default for a fitted name: what the name moves in a short
# draw, measured against the seed scatter (docs/calibrate_draw.md). The barrier's
# sag moves with the bond modulus; the column and the mass drawn do not.
TWIN_DEFAULTS = {"bond_modulus": ("barrier_sag",)}
M_PER_CM = 0.01
# The sag's resolution: a hundredth of an ore radius, far below its seed scatter
# (mm), so that the weights come from the scatter and never divide by zero.
SAG_FLOOR_RADII = 0.01


@dataclasses.dataclass(frozen=True)
class Observables:
    """One member's results. mass, height: [d + 1] accumulated mass [kg] and column
    height [m] after each draw, (0, 0) first; top_mass [kg] or None; model_height
    [m]; boundary_draw, boundary_height [b] (m above the drawpoint level),
    half_width [b] [m]; total_mass, hangup_mass [kg]."""

    mass: np.ndarray
    height: np.ndarray
    top_mass: Optional[float]
    model_height: float
    boundary_draw: np.ndarray
    boundary_height: np.ndarray
    half_width: np.ndarray
    total_mass: float
    hangup_mass: float
    barrier_sag: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))


def _draws_column(folder: Path, name: str, rows: int) -> np.ndarray:
    """Column ``name`` of draws.csv [rows]: NaN where the file does not have it (an older run's)."""
    with (folder / draw_results.DRAWS_FILE).open(newline="") as handle:
        table = list(csv.DictReader(handle))
    values = np.full(rows, np.nan)
    for i, row in enumerate(table[:rows]):
        try:
            values[i] = float(row.get(name) or "nan")
        except ValueError:
            raise CalibrationInputError(f"{folder / draw_results.DRAWS_FILE}, line {i + 2}: {name} is not a "
                                        f"number: {row.get(name)!r}") from None
    return values


def observables(record: dict) -> Observables:
    """The observables of a finished member (its record, as run_ensemble returns it)."""
    folder = Path(record["folder"])
    res = draw_results.read(folder)
    head = record["results"]
    return Observables(
        mass=np.concatenate([[0.0], res.accumulated_mass]),
        height=np.concatenate([[0.0], res.column_height * M_PER_CM]),
        top_mass=head.get("top_mass"),
        model_height=res.model_height * M_PER_CM,
        boundary_draw=res.boundary_draw,
        boundary_height=res.boundary_height * M_PER_CM,
        half_width=0.5 * (res.x_right - res.x_left) * M_PER_CM,
        total_mass=float(head["total_mass"]),
        hangup_mass=float(head["hangup_mass"]),
        barrier_sag=_draws_column(folder, "barrier_sag", len(res.draw)),
    )


@dataclasses.dataclass(frozen=True)
class Target:
    """Reference data of one kind (see the module docstring).

    kind: one of :data:`KINDS`. x: [k] where the numbers are taken: masses [kg]
    (height), relative masses (relative_height), draw numbers (draw_mass),
    heights [m] or relative heights (boundary), [1] unused (top_mass).
    value: [k] the reference numbers, in the units the member's numbers take.
    sigma: [k] their own standard error (0 for the paper's printed tables).
    floor: the resolution of the member's numbers, added to the scatter (one
    ore radius for heights, one disk's mass for masses). column_height: for
    ``boundary``, the column height [m] at which the boundary is taken.
    relative: ``boundary``'s heights, half-widths and column height are over
    the model's height. label: for reports. correlated: value and sigma
    are a mean over DEM members and its standard error (a twin's data), so
    their errors correlate from number to number as the members' do
    (:func:`scatter_covariance`); False for measured tables.
    """

    kind: str
    x: np.ndarray
    value: np.ndarray
    sigma: np.ndarray
    floor: float
    column_height: float = math.nan
    relative: bool = False
    label: str = ""
    correlated: bool = False

    def __post_init__(self):
        if self.kind not in KINDS:
            raise CalibrationInputError(f"unknown target kind {self.kind!r}; choose one of {', '.join(KINDS)}")
        for name in ("x", "value", "sigma"):
            array = np.asarray(getattr(self, name), float).reshape(-1)
            if not np.all(np.isfinite(array)):
                raise CalibrationInputError(f"{self.label or self.kind}: {name} holds NaN or infinite numbers")
            object.__setattr__(self, name, array)
        if not (self.x.size == self.value.size == self.sigma.size and self.x.size):
            raise CalibrationInputError(f"{self.label or self.kind}: x, value and sigma need the same, "
                                        "non-zero length")


def _boundary_at(obs: Observables, column_height: float, heights: np.ndarray) -> np.ndarray:
    """Half-width [m] at ``heights`` [m] of the draw whose column is nearest ``column_height`` [m]."""
    draws = np.unique(obs.boundary_draw)
    if not draws.size:
        return np.full(heights.shape, np.nan)
    tall = np.interp(draws, np.arange(len(obs.height)), obs.height)  # height after draw d
    draw = draws[np.argmin(np.abs(tall - column_height))]
    rows = (obs.boundary_draw == draw) & np.isfinite(obs.half_width)
    if rows.sum() < 2:
        return np.full(heights.shape, np.nan)
    h, w = obs.boundary_height[rows], obs.half_width[rows]
    order = np.argsort(h)
    # Above the column's top its half-width is 0; below its lowest bin, the lowest bin's.
    return np.interp(heights, h[order], w[order], right=0.0)


def member_vector(target: Target, obs: Observables) -> np.ndarray:
    """The member's numbers [k] for ``target``, NaN where its results cannot give them."""
    if target.kind == "height":
        return np.interp(target.x, obs.mass, obs.height)
    if target.kind == "draw_mass":
        k = target.x.astype(int)
        return np.where(k < len(obs.mass), obs.mass[np.minimum(k, len(obs.mass) - 1)], np.nan)
    if target.kind == "barrier_sag":
        sag = obs.barrier_sag
        return np.array([sag[k - 1] if 1 <= k <= len(sag) else np.nan for k in target.x.astype(int)])
    if target.kind == "top_mass":
        return np.array([np.nan if obs.top_mass is None else obs.top_mass])
    H = obs.model_height
    if target.kind == "relative_height":
        if obs.top_mass is None:
            return np.full(target.x.shape, np.nan)
        return np.interp(target.x * obs.top_mass, obs.mass, obs.height) / H
    if target.kind == "boundary":
        scale = H if target.relative else 1.0
        return _boundary_at(obs, target.column_height * scale, target.x * scale) / scale
    raise CalibrationInputError(f"unknown target kind {target.kind!r}")


# --------------------------------------------------------------------------
# Reference data


def _resolution(setup) -> tuple[float, float]:
    """(one ore radius [m], one ore disk's mass [kg]): the floor of the scatter."""
    return setup.ore_radius, setup.ore_disk_mass()


def paper_targets(setup, kinds: Sequence[str] = ("relative_height", "boundary")) -> list[Target]:
    """The paper's Tables 5 and 6 as targets for ``setup``.

    relative_height: Table 6's draws up to the one that reaches the top
    (paper.TOP_DRAW), as (m / M_top, h / H). boundary: Table 5 in the
    relative form (heights above the drawpoint level, y - H0, and x over the
    paper's model height) at column height H1 / H. The paper scene's own
    setup takes both absolute as well: ``height`` (Table 6's first TOP_DRAW
    draws, kg and m) and ``top_mass``.
    """
    r, _ = _resolution(setup)
    H = setup.outline.ore_height
    t6 = paper.TABLE_6
    before = t6.draw <= paper.TOP_DRAW
    out = []
    for kind in kinds:
        if kind == "relative_height":
            out.append(Target("relative_height", t6.accumulated_mass[before] / paper.TOP_MASS,
                              t6.column_height[before] * M_PER_CM / paper.MODEL_HEIGHT,
                              np.zeros(int(before.sum())), r / H, label="Table 6 (relative)"))
        elif kind == "boundary":
            t5, eq2 = paper.TABLE_5, paper.EQUATION_2
            y = (t5.y - eq2.H0) * M_PER_CM / paper.MODEL_HEIGHT
            out.append(Target("boundary", y, t5.x * M_PER_CM / paper.MODEL_HEIGHT, np.zeros(len(y)), r / H,
                              column_height=eq2.H1 * M_PER_CM / paper.MODEL_HEIGHT, relative=True,
                              label="Table 5 (relative)"))
        elif kind == "height":
            out.append(Target("height", t6.accumulated_mass[before], t6.column_height[before] * M_PER_CM,
                              np.zeros(int(before.sum())), r, label="Table 6"))
        elif kind == "top_mass":
            out.append(Target("top_mass", [0.0], [paper.TOP_MASS], [0.0], _resolution(setup)[1],
                              label="mass at the top"))
        else:
            raise CalibrationInputError(f"the paper gives no target {kind!r}; choose from relative_height, "
                                        "boundary, height, top_mass")
    return out


def csv_targets(path, setup) -> list[Target]:
    """A user's CSV file as a target, in the formats of :mod:`calibration.userdata`.

    A file with a ``mass`` column is Table 6's form (``mass [kg],height [cm]``,
    masses per metre of thickness): a ``height`` target. Any other is a
    column boundary (``x [cm],height [cm]`` from the drawpoint level, or
    ``y`` in the eq. (1) frame with the paper's H0): a ``boundary`` target
    at the column height of the file's highest point. Errors are
    :class:`calibration.userdata.DataFileError` naming the file, row and column.
    """
    r, _ = _resolution(setup)
    table = userdata.read_table(path)
    if table.index(*userdata.MASS_NAMES) is not None:
        heights = userdata.read_column_heights(path)
        heights.table.require_rows(2, "a fit of the draw", (heights.mass_column, heights.height_column))
        return [Target("height", heights.mass, heights.height * M_PER_CM, np.zeros(len(heights.mass)), r,
                       label=Path(path).name)]
    boundary = userdata.read_column_boundary(path)
    boundary.table.require_rows(2, "a fit of the draw", (boundary.x_column, boundary.y_column))
    height = (boundary.y - boundary.H0) * M_PER_CM
    return [Target("boundary", height, boundary.x * M_PER_CM, np.zeros(len(height)), r,
                   column_height=float(np.max(height)), label=Path(path).name)]


def twin_kinds(names: Sequence[str]) -> tuple[str, ...]:
    """The twin's target kinds for fitting ``names`` (:data:`TWIN_DEFAULTS`; height and
    draw_mass for a name not listed there), in the order of :data:`TWIN_KINDS`."""
    chosen = set()
    for name in names:
        chosen.update(TWIN_DEFAULTS.get(name, ("height", "draw_mass")))
    return tuple(k for k in TWIN_KINDS if k in chosen)


def twin_targets(per_seed: Sequence[Observables], setup, masses: int = 8,
                 kinds: Sequence[str] = ("height", "draw_mass")) -> list[Target]:
    """Targets made by the DEM itself: the mean over the members ``per_seed`` (the
    same parameters, different seeds), with the standard error of that mean.

    kinds, among :data:`TWIN_KINDS`: height: at ``masses`` accumulated masses
    evenly between 0 and the smallest final mass of the members (the end left
    out); draw_mass and barrier_sag: after every draw all members ran.
    """
    if len(per_seed) < 2:
        raise CalibrationInputError("a twin experiment's data need at least two seeds (their scatter weighs them)")
    stray = [k for k in kinds if k not in TWIN_KINDS]
    if stray or not kinds:
        raise CalibrationInputError(f"a twin experiment compares {', '.join(TWIN_KINDS)}; got "
                                    f"{', '.join(stray) or 'none'}")
    r, m = _resolution(setup)
    last = min(float(o.mass[-1]) for o in per_seed)
    if last <= 0:
        raise CalibrationInputError("the twin's members drew nothing: no data to fit")
    grid = np.linspace(0.0, last, masses + 2)[1:-1]
    draws = np.arange(1, min(len(o.mass) for o in per_seed))
    floors = dict(height=r, draw_mass=m, barrier_sag=SAG_FLOOR_RADII * r)
    out = []
    for kind in (k for k in TWIN_KINDS if k in kinds):
        x = grid if kind == "height" else draws
        t = Target(kind, x, np.zeros(len(x)), np.zeros(len(x)), floors[kind])
        values = np.array([member_vector(t, o) for o in per_seed])
        if not np.all(np.isfinite(values)):
            raise CalibrationInputError(f"the twin's members do not record {kind} for every draw (results "
                                        "written before draws.csv had it?)")
        out.append(dataclasses.replace(t, value=values.mean(axis=0),
                                       sigma=values.std(axis=0, ddof=1) / math.sqrt(len(per_seed)),
                                       label=f"twin {kind}", correlated=True))
    return out


def seed_covariance(per_seed: np.ndarray) -> np.ndarray:
    """The covariance [K, K] between seeds of a member's K numbers, pooled over
    P parameter points pair by pair of numbers (NaN left out).

    per_seed: [P, S, K] member vectors at P points with S seeds each. A
    member's numbers are correlated: the mass drawn is accumulated from
    draw to draw, and the barrier carries its sag over.
    """
    per_seed = np.asarray(per_seed, float)
    finite = np.isfinite(per_seed)
    dev = np.where(finite, per_seed - np.nanmean(per_seed, axis=1, keepdims=True), 0.0)
    both = np.einsum("psi,psj->pij", finite.astype(float), finite.astype(float))  # seeds giving both numbers
    dof = np.maximum(np.sum(np.maximum(both - 1, 0), axis=0), 1)
    return np.einsum("psi,psj->ij", dev, dev) / dof


def correlation(covariance: np.ndarray) -> np.ndarray:
    """The correlation matrix of ``covariance`` (0 off the diagonal where a variance is 0)."""
    sd = np.sqrt(np.maximum(np.diag(covariance), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.where(np.outer(sd, sd) > 0, covariance / np.outer(sd, sd), 0.0)
    np.fill_diagonal(corr, 1.0)
    return corr


def floors(targets: Sequence[Target]) -> np.ndarray:
    """[K] each number's resolution floor (``Target.floor``), in the targets' order."""
    return np.concatenate([np.full(t.value.size, t.floor) for t in targets])


def scatter_covariance(targets: Sequence[Target], per_seed: np.ndarray, seeds: int,
                       pooled: Optional[np.ndarray] = None) -> np.ndarray:
    """The covariance [K, K] of the errors of the least squares: of the mean over
    ``seeds`` members, less the reference.

    per_seed: [P, S, K] member vectors (:func:`seed_covariance`) that give
    the seeds' variances. pooled: optionally [P', S, K] members at more
    points, whose pooled correlation replaces that of ``per_seed`` (a
    correlation needs more degrees of freedom than a variance; the
    calibration pools it over every point it ran). Covariance = C / seeds +
    the reference's + floor^2 on the diagonal, with C the seeds'
    covariance; the reference's is sigma^2 on the diagonal, and for a
    target made by the DEM (``Target.correlated``, a twin's data) sigma_i
    sigma_j times the members' correlation between those numbers.
    """
    C = seed_covariance(per_seed)
    corr = correlation(C if pooled is None else seed_covariance(pooled))
    sd = np.sqrt(np.diag(C))
    C = corr * np.outer(sd, sd)
    ref = np.concatenate([t.sigma for t in targets])
    made = np.concatenate([np.full(t.value.size, t.correlated) for t in targets])
    floor = floors(targets)
    reference = np.where(np.outer(made, made), corr, np.eye(ref.size)) * np.outer(ref, ref)
    return C / seeds + reference + np.diag(floor**2)


def scatter_sigma(targets: Sequence[Target], per_seed: np.ndarray, seeds: int) -> np.ndarray:
    """The standard errors [K] of the least squares, the weights' denominators:
    sqrt of the diagonal of :func:`scatter_covariance`, sigma^2 = s^2 / seeds
    + reference sigma^2 + floor^2."""
    return np.sqrt(np.diag(scatter_covariance(targets, per_seed, seeds)))
