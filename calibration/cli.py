"""The `calibrate` command: fits of the paper's eqs. (1), (3) and (4) from the paper, a draw or a file.

    calibrate stochastic-medium|castro|column-segments|bond-modulus|all
              [--source paper|RESULTS_DIR | --data FILE.csv] [--json] [--plot FILE]
              [options]

--source paper fits the paper's own tables (Table 5 for eq. (1), Table 6's
first 15 draws for eq. (4)); a RESULTS_DIR is read by `calibration.results`.
The paper prints no boundary points of the final column, so column-segments
needs a RESULTS_DIR or a data file. --data FILE.csv (instead of --source)
fits a user's own measurements, read by `calibration.userdata`, whose
docstring gives the formats: a column boundary ``x [cm],y [cm]`` (eq. (1)
frame; ``height`` instead of ``y`` for heights from the drawpoint level, with
--h0) for stochastic-medium and column-segments, a table ``mass [kg],height
[cm]`` for castro (--thickness for a lab model's kg); lengths in m, cm or mm.
--data is one fit's data, so `all` and bond-modulus refuse it.

bond-modulus (`calibration.bond_modulus`) runs the
differentiable DEM on a reduced barrier scene: with --source paper it is the
twin experiment that recovers the paper's E_bar = 5e7 Pa from the scene's own
response, by Levenberg-Marquardt from 1e6 and 1e9 Pa and by a batched sweep; a
results directory holds no barrier response to fit and is refused. It takes
tens of seconds (most of it compiling), so `all` leaves it out.

With --json one JSON object is printed: the fitted parameters by name, `r2`,
`correlation`, `stderr` (by parameter), `iterations`, `wall_seconds`, and the
paper's values under `paper`; for bond-modulus `E_bar` (= `bond_modulus`, Pa)
with the per-start fits, the sweep and the number of simulations of each
route; for column-segments `r2`, `correlation` and
`iterations` are objects by segment; for `all`, one such object per fit, keyed
by the fit's name. For stochastic-medium, `correlation` is the paper's
"correlation coefficient" (R^2 of eq. (1) on x^2, see
`calibration.stochastic_medium`) and `r2` is R^2 on the fitted quantity.
Non-finite numbers are written as null. Each fit's object has a `flags`
list (empty for a fit to trust), each flag an object with `kind`
("not-converged" or "not-identifiable"), `message`, `parameter` and `part`
(a segment of eq. (3), the residual of eq. (1), an L-M start of
bond-modulus), see `calibration.verdicts`; the text output prints each as a
line ``warning: ...`` after its table.

Exit status (also in `calibrate --help`): 0 on success; 2 when the input
cannot be calibrated (too few points, y outside (0, H1 + H0], NaN, a results
directory without the needed files, a data file the fit cannot read, with
its row and column, a fit this command does not have), the message on
stderr; 4 when every fit ran but one is flagged (the solver did not converge,
or a standard error exceeds its parameter's magnitude). `all` exits 2 if a
fit could not run, else 4 if any fit is flagged.

`calibrate ensemble` runs many draws side by side (`calibration.ensemble`):

    calibrate ensemble [--scene quick|paper] --set NAME=V1,V2,... [--set ...]
              [--seeds 0,1] [--workers N | --scheduler ADDRESS] --out DIR
              [--json] [--figures] [--no-cache]

one member per combination of the --set values (NAME a numeric field of the
draw's setup) and seed, on a local pool of N processes (default one per core)
or a Dask cluster. Progress goes to stderr, a table of the members (or with
--json, ensemble.json) to stdout. Exit status 0 when every member ran, 2 for
bad usage or an --out folder holding other files, 3 when a member failed,
130 when Ctrl-C stopped it.
Members already in DIR are not rerun (docs/ensemble.md).

`calibrate draw` fits the DEM's own parameters to reference data
(`calibration.draw_calibration`, docs/calibrate_draw.md):

    calibrate draw [--scene quick|paper] [--setup FILE.json] --fit NAME[,NAME...]
              --against paper|FILE.csv|twin:NAME=VALUE[,...] [--method lm|sweep|gradient]
              [--seeds 0,1] [--max-draws N] [--min-draw-mass KG] [--bounds NAME=LOW:HIGH ...]
              [--start NAME=V,...] [--targets KIND,...] [--points N] [--iterations N] [--step FRACTION] [--central]
              [--no-surface] [--workers N | --scheduler ADDRESS] --out DIR [--json]

It writes DIR/fit.json, history.csv, report.md, fit.png, surface.png, and
the members under DIR/members/. Exit status 0 fitted; 2 bad usage or input;
4 fitted but the solver did not converge; 130 stopped by Ctrl-C (the same
command goes on from the finished members).

The fits and their records, tables and plots are built by
`calibration.reports`; this module parses the command line and owns all I/O
of the package besides the readers `calibration.results` and
`calibration.userdata`: printing, the plot file and the exit status.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Sequence

from typing import TYPE_CHECKING

from calibration.errors import CalibrationInputError
from jaxdraw.draw.files import json_text

if TYPE_CHECKING:
    from calibration.reports import Report

# The fits and the draw import JAX, which takes seconds: they are imported when a
# command runs, so that `--help` and a usage error answer at once. The parser's
# choices are therefore written here; tests/test_startup.py checks each against
# the module that defines it.
RESIDUALS = ("x", "x2")  # calibration.stochastic_medium.RESIDUALS
SIDES = ("right", "left", "half_width")  # calibration.results.SIDES
OBJECTIVES = ("sag", "peak-stress")  # calibration.bond_modulus.OBJECTIVES
SWEEP_POINTS = 21  # calibration.bond_modulus.SWEEP_POINTS
SCENES = ("paper", "quick")  # jaxdraw.draw.scenes.SETUPS

FITS = ("stochastic-medium", "castro", "column-segments", "bond-modulus")
EXIT_INPUT = 2
EXIT_MEMBER_FAILED = 3
EXIT_FLAGGED = 4
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as a shell reports Ctrl-C
EXIT_STATUS_HELP = (
    "exit status: 0 fitted; 2 the input cannot be calibrated (bad usage, a bad file "
    "or results directory, too few points; the message on stderr); 4 fitted, but a "
    "fit is flagged by a 'warning:' line: the solver did not converge, or a standard "
    "error exceeds its parameter's magnitude (not identifiable from these data). "
    "`all` exits 2 if a fit could not run, else 4 if any is flagged.")
# Options that only a --data file takes, and the fits they apply to.
DATA_OPTIONS = {"h0": ("stochastic-medium", "column-segments"),
                "drawpoint_half_width": ("column-segments",),
                "thickness": ("castro",)}
# Options that only a results directory takes.
RESULTS_OPTIONS = ("height", "draw", "side")  # read from a results directory only


def _parse_bounds(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"bounds must be four numbers y0,y1,y2,y3 (cm): {text!r}")
    if len(values) != 4:
        raise argparse.ArgumentTypeError(f"bounds must be four numbers y0,y1,y2,y3 (cm): {text!r}")
    return values


def _number(kind: str, low: float, strict: bool):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and (value > low if strict else value >= low)):
            raise argparse.ArgumentTypeError(f"{kind} must be a number {'>' if strict else '>='} "
                                             f"{low:g}: {text!r}")
        return value
    return parse


# The options each fit reads; the others stay accepted (so that a misplaced one
# gets its own message, see _misplaced_option) but are left out of its --help.
OPTION_FITS = {
    "data": ("stochastic-medium", "castro", "column-segments"),
    "top_clearance": ("stochastic-medium", "castro"),
    **DATA_OPTIONS,
    **dict.fromkeys(("residual", "height", "draw", "side"), ("stochastic-medium",)),
    **dict.fromkeys(("bounds", "segment_side"), ("column-segments",)),
    **dict.fromkeys(("objective", "fraction", "tensile_strength", "noise", "sweep_points"), ("bond-modulus",)),
}


def _add(group, fit: str, *flags, **options):
    """``group.add_argument``, its help shown only in the --help of the fits that read it (and of ``all``)."""
    dest = flags[0].lstrip("-").replace("-", "_")
    if fit != "all" and fit not in OPTION_FITS.get(dest, (fit,)):
        options["help"] = argparse.SUPPRESS
    return group.add_argument(*flags, **options)


def _fit_options(fit: str) -> argparse.ArgumentParser:
    """The options of the fits, as a parent parser for ``fit``'s sub-command."""
    common = argparse.ArgumentParser(add_help=False)
    where = common.add_mutually_exclusive_group()
    # No default here: argparse cannot tell `--source paper --data F` from `--data F`
    # when the value is the default; `main` fills in "paper".
    _add(where, fit, "--source", metavar="paper|RESULTS_DIR",
         help="the paper's tables (default) or a `jaxdraw draw` results directory")
    _add(where, fit, "--data", metavar="FILE.csv",
         help="a CSV file of your own: a column boundary 'x [cm],y [cm]' (y from "
              "the column's lowest point, H0 below the drawpoint level; 'height' "
              "for heights from the drawpoint level) for stochastic-medium and "
              "column-segments, 'mass [kg],height [cm]' for castro; m, cm or mm; "
              "see examples/*.csv")
    _add(common, fit, "--json", action="store_true", help="print one JSON object")
    _add(common, fit, "--plot", metavar="FILE",
         help="write a PNG of data, fit and the paper's curve")
    _add(common, fit, "--top-clearance", type=float, default=2.0, metavar="DIAMETERS",
         help="a draw is before the top while column_height < model_height - "
              "DIAMETERS mean particle diameters (default 2; results dirs only)")
    data = common.add_argument_group("--data files")
    _add(data, fit, "--h0", type=_number("--h0", 0.0, strict=False), metavar="CM",
         help="H0, the height of the column's lowest point below the drawpoint "
              "level (cm; default the paper's 3.54); for stochastic-medium, "
              "H1 = y of the apex (the highest point, x = 0) - H0")
    _add(data, fit, "--thickness", type=_number("--thickness", 0.0, strict=True), metavar="M",
         help="castro: the thickness (m) of the model whose masses the file gives "
              "in kg; they are divided by it into kg per metre, as the DEM reports "
              "them (default 1 m, the paper's model)")
    _add(data, fit, "--drawpoint-half-width", type=_number("--drawpoint-half-width", 0.0, strict=True),
         metavar="CM",
         help="column-segments: the x of eq. (3)'s line pivot, the drawpoint edge "
              "(cm; default the paper's 4)")
    eq1 = common.add_argument_group("stochastic-medium")
    _add(eq1, fit, "--residual", choices=RESIDUALS, default="x",
         help="fit eq. (1) on x (reproduces the paper, default) or on x^2")
    _add(eq1, fit, "--height", type=float, metavar="CM",
         help="results dirs: use the draw before the top whose column height is "
              "nearest CM (default: the last draw before the top)")
    _add(eq1, fit, "--draw", type=int, help="results dirs: use this draw's column")
    _add(eq1, fit, "--side", choices=SIDES,
         help="results dirs: which width of the column is x (default half_width)")
    eq3 = common.add_argument_group("column-segments")
    _add(eq3, fit, "--bounds", type=_parse_bounds, metavar="Y0,Y1,Y2,Y3",
         help="segment bounds in cm, eq. (1) frame (default: H0, the paper's "
              "23.94 and 96.74, scaled for a results dir by its model height over "
              "128 cm, and the top of the column)")
    _add(eq3, fit, "--segment-side", choices=("right", "left"), default="right",
         help="which side of the final column to fit (default right, as the paper)")

    bond = common.add_argument_group("bond-modulus")
    _add(bond, fit, "--objective", choices=OBJECTIVES, default="sag",
         help="match the barrier's sag profile (default) or bring the peak bond "
              "stress to --fraction of the tensile strength")
    _add(bond, fit, "--fraction", type=float, default=0.8,
         help="peak-stress: the fraction of the tensile strength (default 0.8)")
    _add(bond, fit, "--tensile-strength", type=float, metavar="PA",
         help="peak-stress: the bond tensile strength (default: the one for which "
              "the paper's E_bar reaches --fraction, a twin experiment)")
    _add(bond, fit, "--noise", type=float, default=0.01,
         help="sag: Gaussian noise on the target, as a fraction of its largest "
              "sag (default 0.01)")
    _add(bond, fit, "--sweep-points", type=int, default=SWEEP_POINTS,
         help=f"moduli in the sweep over 1e6..1e9 Pa (default "
              f"{SWEEP_POINTS})")
    return common


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="calibrate",
        description="Fit the paper's draw-column equations and the barrier's bond modulus to the paper's "
                    "tables, a draw or a CSV file of your own; run ensembles of draws.",
        epilog=EXIT_STATUS_HELP)
    commands = parser.add_subparsers(dest="fit", required=True, metavar="FIT")
    for name, help_text in (
            ("stochastic-medium", "eq. (1): alpha and beta of the draw column"),
            ("castro", "eq. (4): column height against accumulated mass drawn"),
            ("column-segments", "eq. (3): the three segments of the final column"),
            ("bond-modulus", "the barrier's bond modulus through the DEM (twin experiment)"),
            ("all", "every fit of the source's data the source allows (not bond-modulus)")):
        commands.add_parser(name, parents=[_fit_options(name)], help=help_text, description=help_text,
                            epilog=EXIT_STATUS_HELP)
    _ensemble_parser(commands)
    _draw_parser(commands)
    return parser


def _parse_set(text: str) -> tuple[str, tuple]:
    name, eq, values = text.partition("=")
    name = name.strip()
    if not (eq and name and values.strip()):
        raise argparse.ArgumentTypeError(f"--set takes NAME=V1,V2,...: {text!r}")
    parsed = []
    for v in values.split(","):
        try:
            parsed.append(int(v))
        except ValueError:
            try:
                parsed.append(float(v))
            except ValueError:
                raise argparse.ArgumentTypeError(f"--set {name}: {v.strip()!r} is not a number") from None
    return name, tuple(parsed)


def _parse_seeds(text: str) -> tuple[int, ...]:
    try:
        seeds = tuple(int(v) for v in text.split(","))
    except ValueError:
        seeds = ()
    if not seeds or min(seeds) < 0:
        raise argparse.ArgumentTypeError(f"--seeds takes non-negative integers S1,S2,...: {text!r}")
    return seeds


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"--workers must be a positive integer: {text!r}")
    return value


def _ensemble_parser(commands) -> None:
    text = "many draws side by side: every combination of the --set values and seeds"
    p = commands.add_parser("ensemble", help=text, description=text, epilog=(
        "exit status: 0 every member ran (or was in DIR already); 2 bad usage, an unknown "
        "field or value, or an --out folder holding other files; 3 a member failed (its "
        "error in the table and in DIR/ensemble.json); 130 stopped by Ctrl-C (the same command goes "
        "on)."))
    p.add_argument("--scene", choices=SCENES, default="quick",
                   help="the draw's setup (default quick)")
    p.add_argument("--set", dest="sets", type=_parse_set, action="append", default=[],
                   metavar="NAME=V1,V2,...",
                   help="values of a numeric field of the setup (e.g. bond_modulus=1e7,5e7); repeat "
                        "for more fields")
    p.add_argument("--seeds", type=_parse_seeds, default=(0,), metavar="S1,S2,...",
                   help="the seeds of each parameter set (default 0)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_positive_int, metavar="N",
                       help="processes of the local pool (default one per core)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="run on a Dask cluster, e.g. tcp://HOST:8786 (pip install jaxdraw[cluster])")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="the ensemble's folder: one member-KEY folder per member, and ensemble.json")
    p.add_argument("--json", action="store_true", help="print ensemble.json")
    p.add_argument("--figures", action="store_true", help="each member's figures too (slower)")
    p.add_argument("--no-cache", action="store_true", help="no persistent compilation cache in the workers")


DRAW_FILES = ("fit.json", "history.csv", "report.md", "fit.png", "surface.png", "members")


def _draw_parser(commands) -> None:
    text = "fit the DEM's own parameters (rolling resistance, friction, bond modulus, ...) to reference data"
    p = commands.add_parser("draw", help=text, description=text, epilog=(
        "exit status: 0 fitted; 2 bad usage or input (an unknown name, bad bounds, a bad CSV, a foreign "
        "--out folder); 4 fitted, but the solver did not converge; 130 stopped by Ctrl-C (the same command "
        "goes on from the finished members)."))
    p.add_argument("--scene", choices=SCENES, default="quick", help="the draw's setup (default quick)")
    p.add_argument("--setup", metavar="FILE.json",
                   help="changes to the scene's setup: a JSON object of DrawSetup fields ('outline' an object "
                        "of ModelOutline's) and material numbers by name (\"ore.friction\")")
    p.add_argument("--fit", dest="fit_names", required=True, metavar="NAME[,NAME...]",
                   help="parameters to fit: numeric fields of the setup (bond_modulus, ...) or material "
                        "numbers (rolling_resistance and friction are the ore's; ore.friction, barrier.friction ...)")
    p.add_argument("--against", required=True, metavar="paper|FILE.csv|twin:NAME=VALUE,...",
                   help="the paper's Tables 6 (relative) and 5, a CSV file ('mass [kg],height [cm]' or a "
                        "column boundary 'x [cm],height [cm]'), or data the DEM makes at NAME=VALUE")
    p.add_argument("--method", choices=("lm", "sweep", "gradient"), default="lm",
                   help="Levenberg-Marquardt on ensemble finite differences (default), a grid sweep, or "
                        "derivatives through the rollout (refused: not informative for the draw)")
    p.add_argument("--seeds", type=_parse_seeds, default=(0, 1), metavar="S1,S2,...",
                   help="the seeds of every parameter point (default 0,1; at least two: their scatter weighs the fit)")
    p.add_argument("--max-draws", type=_positive_int, metavar="N", help="every member's max_draws")
    p.add_argument("--min-draw-mass", type=_number("--min-draw-mass", 0.0, strict=False), metavar="KG",
                   help="a member ends after a draw that flowed less than KG (default 0: every member runs all "
                        "its draws, where the scene's own rule would end a jammed one early and leave its "
                        "later targets to the other seeds; a --setup file's min_draw_mass is kept)")
    p.add_argument("--bounds", action="append", default=[], metavar="NAME=LOW:HIGH", help="a parameter's bounds")
    p.add_argument("--start", metavar="NAME=V,...", help="the LM's start (default: the scene's values)")
    p.add_argument("--targets", metavar="KIND,...",
                   help="with --against paper: relative_height, boundary (default both), height, top_mass; "
                        "with twin: height, draw_mass, barrier_sag (default: barrier_sag for bond_modulus, "
                        "height and draw_mass for the others)")
    p.add_argument("--points", type=_positive_int, default=5, metavar="N", help="sweep: values per parameter (default 5)")
    p.add_argument("--iterations", type=_positive_int, default=8, metavar="N", help="lm: at most N iterations (default 8)")
    p.add_argument("--step", type=_number("--step", 0.0, strict=True), default=0.1, metavar="FRACTION",
                   help="lm: the finite difference, a fraction of the bounds' width on the parameter's scale "
                        "(default 0.1: a factor 4 in the bond modulus; smaller steps measure chaos)")
    p.add_argument("--central", action="store_true",
                   help="lm: central differences, a step either side of each point (2n points per Jacobian "
                        "instead of n), for a parameter whose effect flattens at one end of its range")
    p.add_argument("--no-surface", dest="surface", action="store_false",
                   help="lm: answer with the LM's best point, not the least squares of a plane through every "
                        "point the fit ran (which averages the chaos of single points, for one more point's "
                        "members; used only where the plane fits its points)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_positive_int, metavar="N", help="processes of the local pool")
    where.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask cluster, e.g. tcp://HOST:8786")
    p.add_argument("--out", required=True, metavar="DIR", help="the fit's folder")
    p.add_argument("--json", action="store_true", help="print fit.json")


def _pairs(text: str, what: str) -> dict:
    out = {}
    for part in filter(None, (t.strip() for t in text.split(","))):
        name, eq, value = part.partition("=")
        try:
            out[name.strip()] = float(value) if eq and name.strip() else float("x")
        except ValueError:
            raise CalibrationInputError(f"{what} takes NAME=VALUE,...: {part!r}") from None
    return out


def _draw(args) -> int:
    from calibration import draw_calibration, draw_params, draw_report
    from jaxdraw.draw import files, scenes

    out = Path(args.out)
    try:
        files.refuse_foreign(out, DRAW_FILES, "a draw calibration's")
        files.check_writable(out)
        scene = scenes.setup(args.scene)
        min_draw_mass = draw_calibration.EVERY_DRAW if args.min_draw_mass is None else args.min_draw_mass
        if args.setup:
            data = draw_calibration.read_setup_file(args.setup)
            scene = draw_calibration.apply_setup_file(data, scene, args.setup)
            if "min_draw_mass" in data:
                if args.min_draw_mass is not None:
                    raise CalibrationInputError(f"min_draw_mass is set in {args.setup} and by --min-draw-mass: "
                                                "give it in one place")
                min_draw_mass = None  # the setup file's own
        bounds = dict(draw_params.parse_bounds(b) for b in args.bounds)
        start = _pairs(args.start, "--start") if args.start else None
        targets = [t.strip() for t in args.targets.split(",")] if args.targets else None
        out.mkdir(parents=True, exist_ok=True)
        fit, problem = draw_calibration.calibrate(
            scene, [n.strip() for n in args.fit_names.split(",") if n.strip()], args.against, out, method=args.method,
            seeds=args.seeds, max_draws=args.max_draws, bounds=bounds, start=start, targets=targets,
            workers=args.workers, scheduler=args.scheduler, points=args.points, step=args.step,
            iterations=args.iterations, central=args.central, surface=args.surface, min_draw_mass=min_draw_mass,
            on_progress=_print_progress)
    except (CalibrationInputError, ValueError, OSError, ImportError) as err:
        return _error(str(err))
    except KeyboardInterrupt:
        print(f"calibrate: stopped; the members that finished are in {out / 'members'}: the same command "
              "goes on from there", file=sys.stderr)
        return EXIT_INTERRUPTED
    record = dict(fit.record(), misfit=draw_report.misfit(fit, problem))
    files.write_atomic(out / "fit.json", json_text(record))
    files.write_atomic(out / "history.csv", draw_report.history_csv(fit, problem))
    files.write_atomic(out / "report.md", draw_report.report_text(fit, problem, args.against))
    for name, figure in (("fit.png", draw_report.curve_figure), ("surface.png", draw_report.surface_figure)):
        figure(fit, problem).savefig(out / name, dpi=100)
    if args.json:
        print(json_text(record))
    else:
        print(draw_report.report_text(fit, problem, args.against))
    return 0 if fit.converged else EXIT_FLAGGED


def _print_progress(info: dict) -> None:
    last = info["last"]
    if last is not None:
        params = " ".join(f"{k}={v:g}" for k, v in last["changes"].items())
        what = (f"{last['results']['draws']} draws, {last['results']['total_mass']:.2f} kg"
                if last["results"] else last["error"])
        print(f"  {last['status']}: seed {last['seed']} {params} ({what})", file=sys.stderr)
    left = "" if info["seconds_left"] is None else f", about {info['seconds_left']:.0f} s left"
    print(f"ensemble: {info['done']}/{info['total']} done ({info['cached']} cached), {info['running']} running, "
          f"{info['failed']} failed; {info['elapsed_seconds']:.0f} s{left}", file=sys.stderr)


def _member_table(records: list[dict], names: list[str]) -> str:
    def cell(v):
        return "—" if v is None else f"{v:.4g}" if isinstance(v, float) else str(v)

    head = ["member", "status", "seed"] + names + ["draws", "total kg", "top draw", "top kg", "wall s", "error"]
    rows = [head]
    for r in records:
        res = r["results"] or {}
        rows.append([Path(r["folder"]).name if r.get("folder") else "—", r["status"], str(r["seed"])]
                    + [cell(r["changes"].get(n)) for n in names]
                    + [cell(res.get(k)) for k in ("draws", "total_mass", "top_draw", "top_mass")]
                    + [cell(r["wall_seconds"]), r["error"] or ""])
    widths = [max(len(row[k]) for row in rows) for k in range(len(head))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in rows)


def _ensemble(args) -> int:
    names = [name for name, _ in args.sets]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        return _error(f"--set {repeated[0]} is given twice: give all its values in one --set")
    from calibration import ensemble

    members = ensemble.grid(args.scene, dict(args.sets), args.seeds)
    try:
        for member in members:
            ensemble.member_setup(member)
        records = ensemble.run_ensemble(members, Path(args.out), workers=args.workers, scheduler=args.scheduler,
                                        on_progress=_print_progress, figures=args.figures,
                                        cache=not args.no_cache)
    except (ValueError, OSError, ImportError) as err:
        return _error(str(err))
    except KeyboardInterrupt:
        print(f"calibrate: stopped; the members that finished are in {args.out}: the same command "
              "goes on from there", file=sys.stderr)
        return EXIT_INTERRUPTED
    if args.json:
        print((Path(args.out) / ensemble.ENSEMBLE_FILE).read_text())
    else:
        print(_member_table(records, names))
    return EXIT_MEMBER_FAILED if any(r["status"] == "failed" for r in records) else 0


def _misplaced_option(args) -> str | None:
    """Why the options do not go together, or None."""
    if args.data is not None and args.fit in ("all", "bond-modulus"):
        if args.fit == "all":
            return ("--data is one fit's points: run stochastic-medium or column-segments "
                    "on a column-boundary file, castro on a column-height file")
        return ("bond-modulus fits the DEM's barrier response, which a data file does not "
                "hold; run it without --data")
    for name, fits in DATA_OPTIONS.items():
        if getattr(args, name) is not None and (args.data is None or args.fit not in fits):
            flag = "--" + name.replace("_", "-")
            return f"{flag} applies to {' and '.join(fits)} with --data FILE.csv"
    for name in RESULTS_OPTIONS:
        if getattr(args, name) is not None and (args.data is not None or args.source == "paper"):
            what = "picks a draw" if name != "side" else "picks the width of the column"
            held = "a --data file holds one column" if args.data is not None else "the paper's Table 5 is one column"
            return f"--{name} {what} of a results directory; {held}"
    return None


def _write_plot(reports: list[Report], path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import pyplot

    figure, axes = pyplot.subplots(1, len(reports), figsize=(5.0 * len(reports), 4.5),
                                   squeeze=False)
    for report, ax in zip(reports, axes[0]):
        report.plot(ax)
    figure.tight_layout()
    try:
        figure.savefig(path, dpi=110)
    finally:
        pyplot.close(figure)


def _error(message: str) -> int:
    print(f"calibrate: error: {message}", file=sys.stderr)
    return EXIT_INPUT


def main(argv: Sequence[str] | None = None) -> int:
    """Runs `calibrate`; returns the exit status (0; 2 input that cannot be fitted; 4 flagged)."""
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:
        # argparse has printed its usage message; keep its status (2 for bad usage).
        return int(exit_.code or 0)
    if args.fit == "ensemble":
        return _ensemble(args)
    if args.fit == "draw":
        return _draw(args)

    if args.source is None:
        args.source = "paper"
    misplaced = _misplaced_option(args)
    if misplaced is not None:
        return _error(misplaced)

    from calibration.reports import REPORTS, NotApplicable

    names = FITS if args.fit == "all" else (args.fit,)
    reports, skipped, failed = [], {}, False
    for name in names:
        try:
            reports.append(REPORTS[name](args))
        except NotApplicable as reason:
            if args.fit != "all":
                return _error(str(reason))
            skipped[name] = str(reason)
        except CalibrationInputError as reason:
            if args.fit != "all":
                return _error(str(reason))
            skipped[name] = str(reason)
            failed = True
            print(f"calibrate: error: {reason}", file=sys.stderr)

    if args.json:
        if args.fit == "all":
            out = {report.name: report.record for report in reports}
            out.update({name: {"skipped": reason} for name, reason in skipped.items()})
        else:
            out = reports[0].record
        print(json_text(out))
    else:
        for report in reports:
            print(report.text())
            print()
        for name, reason in skipped.items():
            print(f"skipped: {reason}")

    if args.plot and reports:
        try:
            _write_plot(reports, args.plot)
        except OSError as error:
            return _error(f"cannot write the plot {args.plot}: {error}")
    if failed or not reports:
        return EXIT_INPUT
    return EXIT_FLAGGED if any(report.flagged for report in reports) else 0


if __name__ == "__main__":
    sys.exit(main())
