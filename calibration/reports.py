"""The reports of the `calibrate` command: each fit run on its source, as a record, a table and a plot.

A report function takes the command's options (`args`, the namespace that
`calibration.cli` parses; any object with the same attributes will do) and
returns a `Report`: the JSON-ready record of the fit (non-finite numbers as
None), its text table beside the paper's values, its verdict (the
`calibration.verdicts` flags, in the record as `flags` and in the text as
``warning:`` lines), and a function that draws data, fit and the paper's
curve on matplotlib axes (`calibration.plots`). `REPORTS` maps each fit's
name to its function.

The data come from the paper's tables (`--source paper`), a results
directory (`--source DIR`, read by `calibration.results`) or a user's CSV
file (`--data FILE`, read by `calibration.userdata`). Free of I/O besides
those readers: nothing here prints or writes a file; printing, plotting to a
file and exit statuses belong to `calibration.cli`.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from calibration import bond_modulus
from calibration import castro
from calibration import column_segments
from jaxdraw.draw import paper
from calibration import lm
from calibration import plots
from calibration import results as draw_results
from calibration import stochastic_medium
from calibration import userdata
from calibration import verdicts
from calibration.lm import CalibrationInputError

BOND_MODULUS_FROM_RESULTS_MESSAGE = (
    "bond-modulus: a results directory holds no barrier sag profile or bond stresses "
    "to fit E_bar to; use --source paper for the twin experiment on the reduced "
    "barrier scene")
BOND_MODULUS_IN_ALL_MESSAGE = (
    "bond-modulus: a DEM twin experiment rather than a fit of the source's data, and "
    "tens of seconds long; run `calibrate bond-modulus` on its own")
SEGMENTS_FROM_PAPER_MESSAGE = (
    "column-segments: the paper prints eq. (3)'s coefficients but no boundary points "
    "of the final draw column, so there is nothing to fit; pass --source RESULTS_DIR")


class NotApplicable(CalibrationInputError):
    """A fit that has no data for this source (as opposed to bad data)."""


def _number(value):
    """A JSON-safe float: NaN and inf become None."""
    value = float(value)
    return value if math.isfinite(value) else None


def _common(result: lm.FitResult) -> dict:
    return {
        "r2": _number(result.r2),
        "correlation": _number(result.correlation),
        "stderr": {name: _number(result.error(name)) for name in result.names},
        "iterations": int(result.iterations),
        "converged": bool(result.converged),
        "wall_seconds": _number(result.wall_seconds),
    }


class Report:
    """One fit's outcome: its JSON object, its text table, its flags and how to plot it.

    `flags` (`calibration.verdicts.Flag`s) go into the record as its `flags`
    list and after the table as ``warning: ...`` lines.
    """

    def __init__(self, name: str, record: dict, table: list[tuple[str, ...]],
                 header: tuple[str, ...], title: str, plot: Callable,
                 flags: list[verdicts.Flag] = ()):
        self.name, self.record, self.table = name, record, table
        self.header, self.title, self.plot = header, title, plot
        self.flags = list(flags)
        self.record["flags"] = [flag.as_record() for flag in self.flags]

    @property
    def flagged(self) -> bool:
        return bool(self.flags)

    def text(self) -> str:
        widths = [max(len(row[i]) for row in [self.header] + self.table)
                  for i in range(len(self.header))]
        lines = [self.title]
        for row in [self.header] + self.table:
            lines.append("  ".join(cell.ljust(width) for cell, width in zip(row, widths)).rstrip())
        lines += [f"warning: {flag.message}" for flag in self.flags]
        return "\n".join(lines)


def _pm(value, error, digits=4) -> str:
    if error is None or not math.isfinite(error):
        return f"{value:.{digits}g}"
    return f"{value:.{digits + 1}g} +- {error:.2g}"


def _source(args):
    return None if args.source == "paper" else draw_results.read(args.source)


def _data(args):
    """The --data file, or None (`args` from before --data may lack the attribute)."""
    return getattr(args, "data", None)


def _option(args, name):
    return getattr(args, name, None)


# --- eq. (1) ---------------------------------------------------------------


def stochastic_medium_report(args) -> Report:
    data = _data(args)
    results = None if data is not None else _source(args)
    if data is not None:
        x, y, H1, H0 = userdata.stochastic_medium_points(
            userdata.read_column_boundary(data, h0=_option(args, "h0")))
        where = f"{data}"
        draw = None
    elif results is None:
        x, y = paper.TABLE_5.x, paper.TABLE_5.y
        H1, H0 = paper.EQUATION_2.H1, paper.EQUATION_2.H0
        where = "the paper's Table 5"
        draw = None
    else:
        x, y, H1, H0, draw = draw_results.stochastic_medium_points(
            results, height=args.height, draw=args.draw, side=args.side or "half_width",
            clearance_diameters=args.top_clearance)
        where = f"{results.directory}, draw {draw}, {args.side or 'half_width'}"
    fits = {residual: stochastic_medium.fit(x, y, H1, H0, residual=residual)
            for residual in stochastic_medium.RESIDUALS}
    chosen = fits[args.residual]
    other = fits["x2" if args.residual == "x" else "x"]
    reference = paper.EQUATION_2

    def summary(fit):
        return {"residual": fit.residual, "alpha": _number(fit.alpha),
                "beta": _number(fit.beta), "flow_coefficient": _number(fit.flow_coefficient),
                "r2": _number(fit.fit.r2), "correlation": _number(fit.correlation)}

    record = {
        "alpha": _number(chosen.alpha),
        "beta": _number(chosen.beta),
        "flow_coefficient": _number(chosen.flow_coefficient),
        **_common(chosen.fit),
        "residual": chosen.residual,
        "pearson_r": _number(chosen.fit.correlation),
        "H1": H1, "H0": H0, "points": int(np.size(x)),
        "source": args.source if data is None else str(data),
        "draw": draw,
        "other_residual": summary(other),
        "paper": {"alpha": reference.alpha, "beta": reference.beta,
                  "flow_coefficient": reference.flow_coefficient,
                  "correlation": reference.correlation},
    }
    # The paper's correlation is R^2 on x^2, not Pearson's r: shown as such.
    record["correlation"] = _number(chosen.correlation)
    record["stderr"]["flow_coefficient"] = _number(chosen.flow_coefficient_stderr)

    header = ("", "residual on x", "residual on x^2", "paper")
    fx, f2 = fits["x"], fits["x2"]
    table = [
        ("alpha", _pm(fx.alpha, fx.fit.error("alpha")), _pm(f2.alpha, f2.fit.error("alpha")),
         f"{reference.alpha}"),
        ("beta", _pm(fx.beta, fx.fit.error("beta")), _pm(f2.beta, f2.fit.error("beta")),
         f"{reference.beta}"),
        ("(alpha+1)*beta", _pm(fx.flow_coefficient, fx.flow_coefficient_stderr),
         _pm(f2.flow_coefficient, f2.flow_coefficient_stderr), f"{reference.flow_coefficient}"),
        ("R^2 on x^2 (paper's correlation)", f"{fx.correlation:.4f}", f"{f2.correlation:.4f}",
         f"{reference.correlation}"),
        ("R^2 on fitted quantity", f"{float(fx.fit.r2):.4f}", f"{float(f2.fit.r2):.4f}", ""),
        ("iterations", f"{int(fx.fit.iterations)}", f"{int(f2.fit.iterations)}", ""),
    ]
    title = (f"eq. (1) stochastic-medium column, {where}: {np.size(x)} points, "
             f"H1 = {H1:.4g} cm, H0 = {H0:.4g} cm")

    def plot(axes):
        plots.stochastic_medium(axes, x, y, H1, H0, (fx, f2), reference)

    flags = verdicts.flags(chosen.fit, fit="stochastic-medium",
                           part=f"residual on {chosen.residual}")
    return Report("stochastic-medium", record, table, header, title, plot, flags)


# --- eq. (4) ---------------------------------------------------------------


def castro_report(args) -> Report:
    data = _data(args)
    results = None if data is not None else _source(args)
    thickness = None
    if data is not None:
        heights = userdata.read_column_heights(data, thickness=_option(args, "thickness"))
        mass, height = userdata.castro_points(heights)
        thickness = heights.thickness
        where = f"{data}, {np.size(mass)} draws"
    elif results is None:
        mass, height = castro.table_6_points()
        where = f"the paper's Table 6, first {paper.CASTRO_DRAWS} draws"
    else:
        mass, height = draw_results.castro_points(results, args.top_clearance)
        where = f"{results.directory}, {np.size(mass)} draws before the top"
    fit = castro.fit(mass, height)
    reference = paper.TABLE_7
    record = {**fit.as_dict(), **_common(fit), "points": int(np.size(mass)),
              "source": args.source if data is None else str(data),
              "paper": {"h0": reference.h0, "m_h": reference.m_h, "c": reference.c,
                        "r2": reference.r2}}
    header = ("", "fit", "paper (Table 7)")
    table = [(name, _pm(fit.value(name), fit.error(name)), f"{getattr(reference, name):g}")
             for name in castro.PARAMETER_NAMES]
    table += [("R^2", f"{float(fit.r2):.4f}", f"{reference.r2}"),
              ("iterations", f"{int(fit.iterations)}", "")]
    units = "m in kg" if thickness in (None, 1.0) else (
        f"m in kg per metre of thickness (the file's masses / {thickness:g} m)")
    if data is not None:
        record["thickness"] = thickness
    title = f"eq. (4) Castro et al. (2007), {where}: h in cm, {units}"

    def plot(axes):
        plots.castro(axes, mass, height, np.asarray(fit.params), reference)

    flags = verdicts.flags(fit, fit="castro")
    return Report("castro", record, table, header, title, plot, flags)


# --- eq. (3) ---------------------------------------------------------------


def column_segments_report(args) -> Report:
    data = _data(args)
    results = None if data is not None else _source(args)
    if data is not None:
        boundary = userdata.read_column_boundary(data, h0=_option(args, "h0"))
        x, y = userdata.final_column_points(boundary)
        draw = None
        bounds = args.bounds if args.bounds is not None else draw_results.bounds_for(
            boundary.H0, y)
        pivot = userdata.line_pivot(boundary, _option(args, "drawpoint_half_width"))
        where = f"{data}"
    elif results is None:
        raise NotApplicable(SEGMENTS_FROM_PAPER_MESSAGE)
    else:
        x, y, draw = draw_results.final_column_points(results, side=args.segment_side)
        bounds = args.bounds if args.bounds is not None else draw_results.segment_bounds(
            results, y)
        pivot = draw_results.line_pivot(results)
        where = f"{results.directory}, draw {draw}, {args.segment_side} side"
    try:
        fit = column_segments.fit(x, y, bounds, pivot)
    except CalibrationInputError as error:
        if data is None or args.bounds is not None:
            raise
        raise CalibrationInputError(
            f"{data}: {error}; the default bounds are H0 and the paper's "
            f"{', '.join(f'{b:g}' for b in paper.EQUATION_3.bounds[1:3])} cm and the top "
            "of the points: pass --bounds Y0,Y1,Y2,Y3 for a model of another size") from None
    reference = paper.EQUATION_3
    record = dict(fit.as_dict())
    record.update({
        "r2": {s: _number(fit.segment(s).r2) for s in column_segments.SEGMENTS},
        "correlation": {s: _number(fit.segment(s).correlation) for s in column_segments.SEGMENTS},
        "stderr": {name: _number(fit.segment(s).error(name))
                   for s in column_segments.SEGMENTS for name in fit.segment(s).names},
        "iterations": {s: int(fit.segment(s).iterations) for s in column_segments.SEGMENTS},
        "converged": {s: bool(fit.segment(s).converged) for s in column_segments.SEGMENTS},
        "wall_seconds": _number(fit.wall_seconds),
        "bounds": list(fit.bounds), "pivot": list(fit.pivot), "draw": draw,
        "points": int(np.size(x)), "unused_points": fit.unused_points,
        "source": args.source if data is None else str(data),
        "paper": {**{name: getattr(reference, name) for name in column_segments.PARAMETER_NAMES},
                  "r2": {"ellipsoid": reference.ellipsoid_r2,
                         "exponential": reference.exponential_r2},
                  "bounds": list(reference.bounds)},
    })
    header = ("", "fit", "paper (eq. 3)")
    table = []
    for segment in column_segments.SEGMENTS:
        result = fit.segment(segment)
        for name in result.names:
            table.append((name, _pm(result.value(name), result.error(name)),
                          f"{getattr(reference, name):g}"))
        printed = {"ellipsoid": reference.ellipsoid_r2,
                   "exponential": reference.exponential_r2}.get(segment)
        table.append((f"R^2 {segment}", f"{float(result.r2):.4f}",
                      "" if printed is None else f"{printed}"))
    title = (f"eq. (3) final column, {where}: "
             f"{np.size(x)} points, bounds {', '.join(f'{b:.4g}' for b in fit.bounds)} cm")

    def plot(axes):
        plots.column_segments(axes, x, y, fit)

    flags = [flag for segment in column_segments.SEGMENTS
             for flag in verdicts.flags(fit.segment(segment), fit="column-segments",
                                        part=f"{segment} segment")]
    return Report("column-segments", record, table, header, title, plot, flags)


# --- bond modulus ------------------------------------------------------------


def bond_modulus_report(args) -> Report:
    if args.fit == "all":
        raise NotApplicable(BOND_MODULUS_IN_ALL_MESSAGE)
    if args.source != "paper":
        raise NotApplicable(BOND_MODULUS_FROM_RESULTS_MESSAGE)
    if not (math.isfinite(args.noise) and args.noise >= 0):
        raise CalibrationInputError(f"bond-modulus: --noise must be >= 0, got {args.noise}")
    if args.sweep_points < 3:
        raise CalibrationInputError(
            f"bond-modulus: --sweep-points must be at least 3, got {args.sweep_points}")
    model = bond_modulus.barrier_model()
    twin = bond_modulus.twin_experiment(
        model, objective=args.objective, noise=args.noise if args.objective == "sag" else 0.0,
        fraction=args.fraction, tensile_strength=args.tensile_strength,
        sweep_points=args.sweep_points)
    best, trial = twin.best, twin.sweep
    modulus = best.value("bond_modulus")
    truth = twin.truth

    def error(value):
        return None if truth is None else _number(value / truth - 1.0)

    def lm_record(start, result):
        return {"start": start, "bond_modulus": _number(result.value("bond_modulus")),
                "stderr": _number(result.error("bond_modulus")),
                "relative_error": error(result.value("bond_modulus")),
                "iterations": int(result.iterations),
                "simulations": bond_modulus.simulations_of(result),
                "converged": bool(result.converged),
                "status": lm.Status(int(result.status)).message,
                "wall_seconds": _number(result.wall_seconds)}

    fits = [lm_record(start, result) for start, result in zip(twin.starts, twin.fits)]
    config = model.config
    record = {
        "E_bar": _number(modulus),
        "bond_modulus": _number(modulus),
        **_common(best),
        "relative_error": error(modulus),
        "simulations": {"levenberg_marquardt": bond_modulus.simulations_of(best),
                        "sweep": trial.simulations},
        "objective": args.objective,
        "objective_description": twin.objective.description,
        "truth": truth,
        "noise": args.noise if args.objective == "sag" else 0.0,
        "fits": fits,
        "sweep": {"best": trial.best, "points": trial.simulations,
                  "range": list(config.modulus_range), "log_spacing": trial.log_spacing,
                  "simulations": trial.simulations, "wall_seconds": _number(trial.wall_seconds),
                  "lm_within_resolution": bool(
                      abs(math.log(modulus / trial.best)) <= 0.5 * trial.log_spacing * (1 + 1e-9))},
        "scene": {"disks": model.scene.n_particles, "free_disks": int(model.free.size),
                  "fill_layers": config.fill_layers, "drop_height": config.drop_height,
                  "impact_speed": bond_modulus.impact_speed(config), "steps": model.n_steps,
                  "dt": model.dt, "loading_time": model.loading_time,
                  "damping_rate": model.damping_rate, "settled_modulus": config.settled_modulus,
                  "particle_steps": model.particle_steps, "precision": config.precision},
        "compile_seconds": {k: _number(v) for k, v in model.compile_seconds.items()},
        "source": args.source,
        "paper": {"bond_modulus": bond_modulus.PAPER_BOND_MODULUS},
    }
    if args.objective == "peak-stress":
        strength, fraction = (float(v) for v in twin.objective.data)
        record.update(tensile_strength=strength, fraction=fraction)

    header = ("route", "E_bar (Pa)", "vs truth", "iterations", "simulations", "seconds")
    table = []
    for start, result, row in zip(twin.starts, twin.fits, fits):
        table.append((f"L-M from {start:.0e}", _pm(row["bond_modulus"], row["stderr"]),
                      "" if row["relative_error"] is None else f"{row['relative_error']:+.2e}",
                      f"{row['iterations']}", f"{row['simulations']}",
                      f"{row['wall_seconds']:.3g}"))
    table.append((f"sweep, one vmap of {trial.simulations}", f"{trial.best:.4g}",
                  "" if truth is None else f"{trial.best / truth - 1:+.2e}", "",
                  f"{trial.simulations}", f"{trial.wall_seconds:.3g}"))
    table.append(("paper (trial and error)", f"{bond_modulus.PAPER_BOND_MODULUS:g}", "", "", "", ""))
    title = (f"bond modulus E_bar, twin experiment ({twin.objective.description}"
             f"{f', noise {args.noise:g} of the largest sag' if args.objective == 'sag' else ''}): "
             f"{model.scene.n_particles} disks, {model.n_steps} steps of {model.dt:.3g} s, "
             f"{config.precision}; sweep resolution x{math.exp(trial.log_spacing):.3g}; "
             f"compiling took {sum(model.compile_seconds.values()):.3g} s")

    def plot(axes):
        plots.bond_modulus(axes, twin, truth)

    flags = [flag for start, result in zip(twin.starts, twin.fits)
             for flag in verdicts.flags(result, fit="bond-modulus",
                                        part=f"L-M from {start:.0e} Pa")]
    return Report("bond-modulus", record, table, header, title, plot, flags)


REPORTS = {
    "stochastic-medium": stochastic_medium_report,
    "castro": castro_report,
    "column-segments": column_segments_report,
    "bond-modulus": bond_modulus_report,
}


