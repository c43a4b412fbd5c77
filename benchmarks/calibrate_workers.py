#!/usr/bin/env python3
"""Does a calibration scale out? The same `calibrate draw` fit on 1 and on 2 local workers (issue 11).

The fit is the test suite's twin (``tests/test_calibration_draw.py``): the
shallow tiny draw of ``benchmarks/shallow_tiny.json``, the bond modulus
fitted by the ensemble LM from 1e3 Pa back to data made at 1e4 Pa, seeds 0
and 1, 3 iterations. It runs ``--rounds`` times on each worker count, by
turns (1, 2, 1, 2, ...), each run into a fresh folder (nothing cached
between runs) and on its own pool (worker start-up and JAX import
included). Before the first, one untimed run of the same fit fills a fresh
persistent compilation cache, so every timed run loads the compiled step:
the steady state of a user's second calibration.

For each run it reports the fit's wall time (``fit.json``'s
``wall_seconds``: the LM's ensembles) and the whole call's (the twin's data,
the pool's start and the report included), the members run, the fitted
value, and ``uptime``'s load before and after. The ratio is the median of
the 2-worker runs' times over the median of the 1-worker runs' (the issue's
target: at most 0.75). Every run must state the same fit bit for bit.
Results go to ``OUT/calibrate_workers.json`` and a table on stdout.

Usage::

    python benchmarks/calibrate_workers.py [--rounds 2] [--out out/benchmark-calibrate-workers]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(HERE))  # benchmarks/machine.py

import machine as host  # noqa: E402  (benchmarks/machine.py)

NAME, TRUTH, START, BOUNDS, STEP, ITERATIONS = "bond_modulus", 1e4, 1e3, (1e2, 1e6), 0.125, 3


def _load() -> str:
    return ", ".join(f"{v:.2f}" for v in host.load_average())


def _fit(folder: Path, workers: int) -> dict:
    from calibration import draw_calibration
    from jaxdraw.draw import scenes

    setup = draw_calibration.setup_from_json(HERE / "shallow_tiny.json", scenes.setup("quick"))
    before = _load()
    t0 = time.perf_counter()
    result, _ = draw_calibration.calibrate(
        setup, [NAME], f"twin:{NAME}={TRUTH:g}", folder, method="lm", seeds=(0, 1), bounds={NAME: BOUNDS},
        start={NAME: START}, workers=workers, step=STEP, iterations=ITERATIONS)
    total = time.perf_counter() - t0
    rec = result.record()
    return dict(workers=workers, fit_seconds=rec["wall_seconds"], total_seconds=total,
                simulations=rec["simulations"], params=rec["params"], stderr_log10=rec["stderr_log10"],
                load_before=before, load_after=_load())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=2, help="runs on each worker count, by turns (default 2)")
    parser.add_argument("--out", type=Path, default=REPO / "out" / "benchmark-calibrate-workers")
    args = parser.parse_args(argv)
    if args.rounds < 1:
        parser.error("--rounds must be positive")

    runs_dir = args.out / "runs"
    shutil.rmtree(runs_dir, ignore_errors=True)
    runs_dir.mkdir(parents=True)
    # A cache of this script's own: what the timed runs load is what the warm-up stored.
    os.environ["JAXDRAW_CACHE_DIR"] = tempfile.mkdtemp(prefix="jaxdraw-calibrate-workers-cache-")
    t0 = time.perf_counter()
    _fit(runs_dir / "warm-up", 2)
    warm_up = time.perf_counter() - t0
    runs = [_fit(runs_dir / f"run-{k}-workers-{w}", w) for k in range(args.rounds) for w in (1, 2)]
    median = {w: statistics.median(r["fit_seconds"] for r in runs if r["workers"] == w) for w in (1, 2)}
    median_total = {w: statistics.median(r["total_seconds"] for r in runs if r["workers"] == w) for w in (1, 2)}
    ratio, ratio_total = median[2] / median[1], median_total[2] / median_total[1]
    identical = all(r["params"] == runs[0]["params"] and r["stderr_log10"] == runs[0]["stderr_log10"] for r in runs)
    report = dict(machine=host.describe(), source=host.git_source(), fit=dict(
        name=NAME, truth=TRUTH, start=START, bounds=BOUNDS, step=STEP, iterations=ITERATIONS, seeds=[0, 1]),
        warm_up_seconds=warm_up, runs=runs, ratio_fit=ratio, ratio_total=ratio_total, target=0.75,
        meets_target=ratio <= 0.75, identical_results=identical)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "calibrate_workers.json").write_text(json.dumps(report, indent=2) + "\n")

    print(f"calibrate draw, the suite's tiny twin ({NAME} {START:g} -> truth {TRUTH:g} Pa); {host.cpu_model()}, "
          f"{host.usable_cores()} cores; {report['source']}; {report['machine']['date']}")
    print(f"warm-up (fills the compilation cache): {warm_up:.1f} s")
    print("| workers | fit s | whole call s | members | fitted Pa | load before | load after |")
    print("|---:|---:|---:|---:|---:|---|---|")
    for r in runs:
        print(f"| {r['workers']} | {r['fit_seconds']:.1f} | {r['total_seconds']:.1f} | {r['simulations']} | "
              f"{r['params'][NAME]:.4g} | {r['load_before']} | {r['load_after']} |")
    print(f"2 workers / 1 worker (medians): fit {ratio:.2f}, whole call {ratio_total:.2f} "
          f"(target <= 0.75: {'met' if ratio <= 0.75 else 'not met'}); same fit in every run: {identical}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
