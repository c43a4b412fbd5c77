"""What `calibrate draw` writes about a fit: report.md, history.csv and the figures, as text and figures.

The command (`calibration.cli`) writes them to its folder; nothing here
touches a file.
"""

from __future__ import annotations

import csv
import io
import math

import numpy as np

from calibration.draw_fit import SURFACE_REACH, DrawFit, Problem

__all__ = ["units", "history_csv", "misfit", "report_text", "curve_figure", "surface_figure"]

UNITS = {"height": ("kg", "m"), "relative_height": ("m / M_top", "h / H"), "draw_mass": ("draw", "kg"),
         "top_mass": ("", "kg"), "boundary": ("height [m]", "half-width [m]"),
         "barrier_sag": ("draw", "sag [m]")}


def units(target) -> tuple[str, str]:
    """(x, value) units of a target: a relative boundary is over the model's height."""
    if target.kind == "boundary" and target.relative:
        return "height / H", "half-width / H"
    return UNITS[target.kind]


def history_csv(fit: DrawFit, problem: Problem) -> str:
    """history.csv: one row per member of every evaluation."""
    columns = ["evaluation", "role", "seed", *problem.names, "status", "draws", "total_mass", "hangup_mass",
               "member", "error"]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, columns, lineterminator="\n")
    writer.writeheader()
    for row in fit.history:
        writer.writerow({k: ("" if row.get(k) is None else row[k]) for k in columns})
    return buf.getvalue()


def _g(v) -> str:
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.4g}"


def misfit(fit: DrawFit, problem: Problem) -> list[dict]:
    """Per target: its label, units and the root mean square of (mean over seeds - reference) at the
    fit (``fitted``) and, for the LM, at its start (``start``, else None), in the target's units."""
    out, k = [], 0
    for t in problem.targets:
        m = t.value.size

        def rms(v):
            return float(np.sqrt(np.mean((v[k:k + m] - t.value) ** 2)))

        out.append(dict(target=t.label or t.kind, kind=t.kind, units=units(t)[1], fitted=rms(fit.fitted),
                        start=None if fit.start_fitted is None else rms(fit.start_fitted)))
        k += m
    return out


def report_text(fit: DrawFit, problem: Problem, against: str) -> str:
    """report.md: the parameters with their uncertainty, the cost, the fitted numbers
    beside the reference, and the share of mass that hang-up clearing pulled out."""
    lines = [f"# calibrate draw: {fit.method}", "",
             f"Scene `{problem.scene if isinstance(problem.scene, str) else problem.scene.name}`, against "
             f"`{against}`, seeds {', '.join(map(str, problem.seeds))}"
             + (f", {', '.join(f'{k} = {v}' for k, v in problem.changes)}" if problem.changes else "") + ".", "",
             "| parameter | value | standard error | bounds | scale |", "|---|---|---|---|---|"]
    for p in problem.parameters:
        se_u = fit.stderr_log10.get(p.name, math.nan) if p.log else fit.stderr[p.name]
        scale = f"log10 (+- {_g(se_u)}: a factor {_g(10.0**se_u)})" if p.log and math.isfinite(se_u) else (
            "log10" if p.log else "linear")
        lines.append(f"| {p.name} | {_g(fit.params[p.name])} | {_g(fit.stderr[p.name])} | "
                     f"{_g(p.low)} .. {_g(p.high)} | {scale} |")
        if not se_u <= 0.5 * p.width():
            lines.append(f"|  | *not identifiable from these data: its standard error spans half its bounds* | | | |")
    lines += ["", f"Status: {fit.status}. Iterations: {fit.iterations}. Simulations (distinct members): "
              f"{fit.simulations}. Wall time: {fit.wall_seconds:.0f} s on {fit.workers} worker(s). "
              f"chi^2 = {fit.chi2:.3g} over {fit.dof} degrees of freedom."]
    if fit.derivative:
        lines += ["", f"Jacobian: {fit.derivative}."]
    rs = fit.surface
    if rs is not None:
        best = ", ".join(f"{k} = {_g(v)}" for k, v in (fit.lm_params or {}).items())
        if rs["used"]:
            lines += ["", f"Answer: the least squares of a plane through the seeds' means at the {rs['points']} "
                      f"points the fit ran (a response surface, weighted within {_g(SURFACE_REACH)} steps of the "
                      f"LM's best point, {best}; it averages the chaos of single points); its points scatter "
                      f"about it by {_g(rs['lack_of_fit'])} times their seed noise (at most {_g(rs['limit'])} "
                      "for a plane). The numbers below are its own point's members'."]
        else:
            lines += ["", f"Answer: the LM's best point. A plane through the {rs['points']} points the fit ran "
                      f"was not used: {rs['why']}."]
    if len(problem.parameters) > 1:
        names = problem.names
        lines += ["", "Correlation:", "", "| | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
        for name, row in zip(names, fit.correlation):
            lines.append(f"| {name} | " + " | ".join(_g(c) for c in row) + " |")
    share = fit.hangup_share
    lines += ["", f"Hang-up clearing pulled out {_g(100 * share)} % of the mass drawn at the fitted parameters "
              "(mean over the seeds)" + (": the fit needs none of it." if share == 0 else ".")]
    lines += ["", "Root mean square misfit (mean over the seeds against the reference), per target:", "",
              "| target | units | at the start | at the fit |", "|---|---|---|---|"]
    for m in misfit(fit, problem):
        lines.append(f"| {m['target']} | {m['units']} | {_g(m['start'])} | {_g(m['fitted'])} |")
    start = fit.start_fitted is not None
    lines += ["", "| target | x | reference | " + ("start | " if start else "") + "fitted | sigma |",
              "|---|---|---|---|---|" + ("---|" if start else "")]
    k = 0
    for t in problem.targets:
        for x, v in zip(t.x, t.value):
            lines.append(f"| {t.label or t.kind} | {_g(float(x))} | {_g(float(v))} | "
                         + (f"{_g(float(fit.start_fitted[k]))} | " if start else "")
                         + f"{_g(float(fit.fitted[k]))} | {_g(float(fit.sigma[k]))} |")
            k += 1
    return "\n".join(lines) + "\n"


def curve_figure(fit: DrawFit, problem: Problem):
    """The fitted numbers (mean over the seeds at the best point) beside the reference, one panel per target."""
    from matplotlib.figure import Figure

    n = len(problem.targets)
    fig = Figure(figsize=(4.5 * n, 4.0))
    k = 0
    for i, t in enumerate(problem.targets):
        ax = fig.add_subplot(1, n, i + 1)
        m = t.value.size
        ax.errorbar(t.x, t.value, yerr=fit.sigma[k:k + m], fmt="o", label="reference (+- sigma)")
        if fit.start_fitted is not None:
            ax.plot(t.x, fit.start_fitted[k:k + m], "^:", color="0.5", label="start")
        ax.plot(t.x, fit.fitted[k:k + m], "s-", label=f"fitted ({fit.method})")
        x, y = units(t)
        ax.set(title=t.label or t.kind, xlabel=x, ylabel=y)
        ax.legend(fontsize=8)
        k += m
    fig.tight_layout()
    return fig


def surface_figure(fit: DrawFit, problem: Problem):
    """The sweep's chi^2 over the grid (one parameter: a curve; two: a map), or the
    chi^2 of every LM evaluation's centre point."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.0, 4.0))
    ax = fig.add_subplot(1, 1, 1)
    names = problem.names
    if fit.grid is not None and len(names) <= 2:
        axes, chi2 = [np.asarray(a) for a in fit.grid["axes"]], np.asarray(fit.grid["chi2"])
        label = [f"{'log10 ' if p.log else ''}{p.name}" for p in problem.parameters]
        if len(names) == 1:
            ax.semilogy(axes[0], chi2, "o-")
            ax.set(xlabel=label[0], ylabel="chi^2")
        else:
            image = ax.pcolormesh(axes[0], axes[1], np.log10(np.maximum(chi2.T, 1e-3)), shading="nearest")
            fig.colorbar(image, ax=ax, label="log10 chi^2")
            ax.set(xlabel=label[0], ylabel=label[1])
    else:
        centres = [r for r in fit.history if r["role"] == "centre" and r["seed"] == problem.seeds[0]]
        ax.plot([r[names[0]] for r in centres], "o-", label="centres tried")
        answer = [r for r in fit.history if r["role"] == "surface" and r["seed"] == problem.seeds[0]]
        if answer:
            ax.plot([len(centres)], [answer[0][names[0]]], "*", markersize=12, label="response surface")
            ax.legend()
        ax.set(xlabel="evaluation", ylabel=names[0], title="LM path")
    fig.tight_layout()
    return fig
