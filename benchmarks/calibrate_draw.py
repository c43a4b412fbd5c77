"""The twin experiment of `calibrate draw` on the quick scene: LM against a grid sweep.

Data made by the DEM at known parameters (default bond_modulus = 2e7 Pa,
seeds 1000+), fitted from a start a factor 10 away by the ensemble LM and by
a grid sweep of the same parameters, on short draws (--max-draws 8: the
barrier's sag, which the modulus moves, grows from draw 4 on; see
docs/calibrate_draw.md). Prints and writes (--out, JSON) each method's
parameters, standard errors, simulations and wall time, whether the truth
lies within two standard errors, and the load average before and after. The
members go to FOLDER/members, so a rerun reruns nothing. --setup changes the
scene as `calibrate draw --setup` does (benchmarks/shallow_tiny.json: the
test suite's shallow tiny draw, members of seconds).

    python benchmarks/calibrate_draw.py [--folder DIR] [--scene quick] [--setup FILE.json]
        [--max-draws 8] [--workers 2]
        [--fit bond_modulus] [--truth bond_modulus=2e7] [--start bond_modulus=2e6]
        [--bounds bond_modulus=1e5:1e9] [--step 0.125] [--targets barrier_sag]
        [--points 5] [--methods lm,sweep] [--central] [--out docs/calibrate_draw_results.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

from calibration import draw_calibration


def _pairs(text):
    return {k: float(v) for k, v in (p.split("=") for p in text.split(","))}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--folder", default="/tmp/calibrate_draw_bench")
    ap.add_argument("--scene", default="quick")
    ap.add_argument("--setup", default=None, help="a JSON file of setup changes, as calibrate draw --setup")
    ap.add_argument("--max-draws", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--fit", default="bond_modulus")
    ap.add_argument("--truth", default="bond_modulus=2e7")
    ap.add_argument("--start", default="bond_modulus=2e6")
    ap.add_argument("--bounds", default="bond_modulus=1e5:1e9")
    ap.add_argument("--step", type=float, default=0.125, help="lm: the step, a fraction of the bounds' width")
    ap.add_argument("--targets", default=None, help="the twin's kinds (default: what the fitted names move)")
    ap.add_argument("--central", action="store_true", help="lm: central differences (calibrate draw --central)")
    ap.add_argument("--points", type=int, default=5)
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--methods", default="lm,sweep")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()

    fit = args.fit.split(",")
    truth = _pairs(args.truth)
    bounds = {k: tuple(float(x) for x in v.split(":")) for k, v in
              (b.split("=") for b in args.bounds.split(",") if b)} if args.bounds else {}
    bounds = {k: v for k, v in bounds.items() if k in fit}
    seeds = tuple(int(s) for s in args.seeds.split(","))
    against = "twin:" + args.truth
    out = dict(scene=args.scene, max_draws=args.max_draws, workers=args.workers, seeds=seeds, truth=truth,
               start=_pairs(args.start), bounds=bounds, load_before=os.getloadavg(), started=time.strftime("%Y-%m-%d %H:%M:%S %Z"),
               methods={})
    scene = args.scene
    if args.setup:
        from jaxdraw.draw import scenes

        scene = draw_calibration.setup_from_json(args.setup, scenes.setup(args.scene))
        out["setup"] = args.setup
    for method in args.methods.split(","):
        t0 = time.perf_counter()
        result, problem = draw_calibration.calibrate(
            scene, fit, against, Path(args.folder), method=method, seeds=seeds,
            max_draws=args.max_draws, bounds=bounds, start=_pairs(args.start), workers=args.workers,
            points=args.points, iterations=args.iterations, step=args.step, central=args.central,
            targets=args.targets.split(",") if args.targets else None)
        rec = result.record()
        rec.pop("correlation", None) if len(fit) == 1 else None
        rec["total_seconds"] = time.perf_counter() - t0  # the twin's data included
        log10 = rec["stderr_log10"]
        rec["truth_within_2_stderr"] = {
            n: (abs(math.log10(rec["params"][n] / truth[n])) <= 2 * log10[n]) if n in log10
            else abs(rec["params"][n] - truth[n]) <= 2 * rec["stderr"][n] for n in fit if n in truth}
        rec["load_after"] = os.getloadavg()
        out["methods"][method] = rec
        print(method, json.dumps(rec, indent=1), flush=True)
    out["load_after"] = os.getloadavg()
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
