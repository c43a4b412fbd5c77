"""Simulations for the same precision: the ensemble LM against grid sweeps, over realisations of a twin's data.

A twin's data are one draw of chaos: S members at the truth with their own
seeds. A method's precision is how far its answer lies from the truth over
many such draws, not the error it states from one. This benchmark makes R
realisations of the data (seeds 1000 r + fit seed, r = 1..R, so r = 1 is
`calibrate draw`'s default), fits each with the LM (forward differences, or
--central) and with a grid sweep at each of --points per parameter (the
grids nest when (big - 1) / (small - 1) is whole: 5, 9, 17), all on the same
fit seeds, and prints per method: simulations per fit, the RMS error against
the truth over the realisations on each parameter's scale (decades for a log
one), the mean stated standard error, and how often the truth lay within two
of them. A grid's members serve every realisation, so only the LM's and the
data's members are new per realisation; the counts are per fit all the same,
as a user with one data set pays them. With --new-fit-seeds the fit seeds are drawn anew as well
(1000 r + 500 + s), so that the errors include the fit seeds' scatter, which a stated error claims
to cover: a grid's members then serve one realisation only. The LM's rows
give its answer (the response surface's point where that was used, see
calibration.draw_fit.response_surface) and, as method "lm best point", the
LM's own best point of the same fit; --no-surface answers with the latter.
--first-realisation R0 starts at r = R0 (fresh seeds for a second sample).

    python benchmarks/lm_vs_sweep.py [--folder DIR] [--setup benchmarks/shallow_tiny.json]
        [--max-draws 5] [--seeds 0,1,2,3] [--fit draw_damping,bond_modulus]
        [--truth draw_damping=0.5,bond_modulus=1e4] [--start draw_damping=0.8,bond_modulus=1e3]
        [--bounds draw_damping=0.1:0.9,bond_modulus=1e2:1e6] [--step 0.125] [--central]
        [--targets draw_mass,barrier_sag] [--iterations 8] [--realisations 5] [--first-realisation 1]
        [--points 17,9,5] [--new-fit-seeds] [--no-surface]
        [--workers 2] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from calibrate_draw import _pairs  # benchmarks/calibrate_draw.py: the script runs from this folder
from calibration import draw_calibration
from calibration.errors import CalibrationInputError
from jaxdraw.draw import scenes


def _errors(record: dict, problem, truth: dict, key: str = "params") -> tuple[dict, dict]:
    """(error against the truth of record[key], stated standard error), each on the parameter's scale."""
    err, stated = {}, {}
    for p in problem.parameters:
        err[p.name] = p.internal(record[key][p.name]) - p.internal(truth[p.name])
        stated[p.name] = record["stderr_log10"][p.name] if p.log else record["stderr"][p.name]
    return err, stated


def _nanmean(values) -> float:
    v = np.asarray(values, float)
    return float(np.mean(v[np.isfinite(v)])) if np.isfinite(v).any() else math.nan


def summarise(rows: list[dict], names: list[str]) -> dict:
    """Per method: simulations per fit, RMS error, mean stated error, coverage of 2 stated errors."""
    out = {}
    for method in dict.fromkeys(r["method"] for r in rows):
        mine = [r for r in rows if r["method"] == method]
        out[method] = dict(
            simulations=float(np.mean([r["simulations"] for r in mine])),
            wall_seconds=float(np.mean([r["wall_seconds"] for r in mine])),
            rms_error={n: float(np.sqrt(np.mean([r["error"][n] ** 2 for r in mine]))) for n in names},
            mean_stated={n: _nanmean([r["stated"][n] for r in mine]) for n in names},
            rms_error_over_stated={n: math.sqrt(_nanmean([(r["error"][n] / r["stated"][n]) ** 2 for r in mine]))
                                   for n in names},
            within_2_stated={n: _nanmean([abs(r["error"][n]) <= 2 * r["stated"][n] if math.isfinite(r["stated"][n])
                                          else math.nan for r in mine]) for n in names},
            realisations=len(mine))
    return out


def table(summary: dict, names: list[str]) -> str:
    head = "| method | simulations per fit | " + " | ".join(
        f"{n}: RMS error / mean stated / within 2 stated" for n in names) + " |"
    lines = [head, "|---" * (2 + len(names)) + "|"]
    for method, s in summary.items():
        cells = " | ".join(f"{s['rms_error'][n]:.3g} / {s['mean_stated'][n]:.3g} / {s['within_2_stated'][n]:.0%}"
                           for n in names)
        lines.append(f"| {method} | {s['simulations']:.0f} | {cells} |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--folder", default="/tmp/lm_vs_sweep")
    ap.add_argument("--scene", default="quick")
    ap.add_argument("--setup", default="benchmarks/shallow_tiny.json")
    ap.add_argument("--max-draws", type=int, default=5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seeds", default="0,1,2,3")
    ap.add_argument("--fit", default="draw_damping,bond_modulus")
    ap.add_argument("--truth", default="draw_damping=0.5,bond_modulus=1e4")
    ap.add_argument("--start", default="draw_damping=0.8,bond_modulus=1e3")
    ap.add_argument("--bounds", default="draw_damping=0.1:0.9,bond_modulus=1e2:1e6")
    ap.add_argument("--step", type=float, default=0.125)
    ap.add_argument("--central", action="store_true")
    ap.add_argument("--new-fit-seeds", action="store_true",
                    help="fit seeds 1000 r + 500 + s for realisation r, so that the model's seed scatter varies "
                         "too (every fit runs new members, a grid's as well)")
    ap.add_argument("--targets", default="draw_mass,barrier_sag")
    ap.add_argument("--iterations", type=int, default=8)
    ap.add_argument("--realisations", type=int, default=5)
    ap.add_argument("--first-realisation", type=int, default=1)
    ap.add_argument("--no-surface", dest="surface", action="store_false")
    ap.add_argument("--points", default="17,9,5", help="grid points per parameter, one sweep each ('' for none)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()

    fit = args.fit.split(",")
    truth = _pairs(args.truth)
    bounds = {k: tuple(float(x) for x in v.split(":")) for k, v in (b.split("=") for b in args.bounds.split(","))}
    seeds = tuple(int(s) for s in args.seeds.split(","))
    scene = draw_calibration.setup_from_json(args.setup, scenes.setup(args.scene)) if args.setup else args.scene
    common = dict(max_draws=args.max_draws, bounds=bounds, workers=args.workers,
                  targets=args.targets.split(","))
    grids = sorted((int(k) for k in args.points.split(",") if k.strip()), reverse=True)
    runs = [("lm", None)] + [("sweep", k) for k in grids]
    out = dict(args=vars(args), load_before=os.getloadavg(), started=time.strftime("%Y-%m-%d %H:%M:%S %Z"), rows=[])
    for method, points in runs:
        label = f"sweep {points}^{len(fit)}" if points else "lm central" if args.central else "lm"
        for r in range(args.first_realisation, args.first_realisation + args.realisations):
            data_seeds = [1000 * r + s for s in seeds]
            fit_seeds = [1000 * r + 500 + s for s in seeds] if args.new_fit_seeds else list(seeds)
            t0 = time.perf_counter()
            try:
                result, problem = draw_calibration.calibrate(
                    scene, fit, "twin:" + args.truth, Path(args.folder), method=method, start=_pairs(args.start),
                    step=args.step, central=args.central, iterations=args.iterations, points=points or 5,
                    surface=args.surface, twin_seeds=data_seeds, seeds=fit_seeds, **common)
            except CalibrationInputError as err:  # a start whose members cannot give every number, say
                out.setdefault("failed", []).append(dict(method=label, realisation=r, error=str(err)))
                print(json.dumps(out["failed"][-1]), flush=True)
                continue
            rec = result.record()
            err, stated = _errors(rec, problem, truth)
            row = dict(method=label, realisation=r, data_seeds=data_seeds, fit_seeds=fit_seeds,
                       params=rec["params"], error=err, stated=stated, simulations=rec["simulations"], wall_seconds=rec["wall_seconds"],
                       iterations=rec["iterations"], status=rec["status"], chi2=rec["chi2"], dof=rec["dof"],
                       seconds=time.perf_counter() - t0,
                       load=os.getloadavg())
            if rec.get("lm_params") is not None:
                row["surface"] = rec["surface"]
            out["rows"].append(row)
            print(json.dumps(row), flush=True)
            if rec.get("lm_params") is not None:
                best_err, _ = _errors(rec, problem, truth, "lm_params")
                # its own stated error is not kept: the fit states the answer's
                out["rows"].append(dict(row, method=label + " best point", params=rec["lm_params"], error=best_err,
                                        stated={n: math.nan for n in fit}))
    out["summary"] = summarise(out["rows"], fit)
    out["load_after"] = os.getloadavg()
    print(table(out["summary"], fit))
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
