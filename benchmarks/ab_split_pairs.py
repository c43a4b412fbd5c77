#!/usr/bin/env python3
"""A/B of the pair list cut into K static chunks, each its own chain of contact law and scatter, so that
XLA's CPU runtime may run the chains side by side (``Model.pair_chunks``; every built model takes
``jaxdraw.engine.model.PAIR_CHUNKS``, 1; benchmarks/README.md, "What was tried"). Every variant is the
engine's own code with its chunk count set: "one chain" is K = 1.

The peer scene of ``box2d.py`` (float32 by default) is settled for ``--settle`` steps, then the step
without a rebuild is timed with each K, ``--repeats`` interleaved rounds of ``--inner`` steps in one
compiled loop (``profile_step.interleaved``). Prints wall and CPU time per step and how far the
positions drift apart after ``--inner`` steps (another order of summation).

With ``--whole``, whole runs instead: the scene's 20,000 steps from its start (the pile's collapse,
rebuilds included), each K by turns in one process, ``--repeats`` rounds; prints particle-steps per
second and rebuilds of each run. ``--width-scale`` widens the box as ``box2d.py --scales`` does.

With ``--draw SCENE``, whole draws (``jaxdraw draw --scene SCENE --no-gif``, ``--max-draws`` at most)
by turns in one process; with ``--resume FOLDER`` each variant continues a copy of that draw's
checkpoint instead (to ``--max-draws``). Prints each run's particle-steps per second while stepping
(None after a resume), its wall time, draws, mass drawn and the draw at which the column reached the top.

    python benchmarks/ab_split_pairs.py [--precision float32] [--chunks 2 4 8 16] [--settle 6000]
    python benchmarks/ab_split_pairs.py --whole [--chunks 4] [--repeats 3] [--width-scale 1]
    python benchmarks/ab_split_pairs.py --draw quick [--chunks 4] [--repeats 3] [--max-draws N]
    python benchmarks/ab_split_pairs.py --draw paper --resume FOLDER --max-draws N [--chunks 4]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
for p in (str(HERE), str(HERE.parent)):
    if p not in sys.path:
        sys.path.insert(0, p)

import profile_step as ps  # noqa: E402


def variants(chunks) -> dict:
    """{name: the engine's chunk settings}: one chain, then each count, for every scene size."""
    out = {"one chain": dict(PAIR_CHUNKS=1)}
    out.update({f"{k} chunks": dict(PAIR_CHUNKS=k) for k in chunks})
    return out


def whole_runs(args) -> int:
    """Whole runs of the scene, each chunk count by turns (see the module's docstring)."""
    import os

    from jaxdraw.engine import model as model_lib
    from jaxdraw.engine import runner

    scene = ps.peer_scene(args.precision, 20000, args.width_scale)
    for round_ in range(args.repeats):
        for name, patch in variants(args.chunks).items():
            with ps._patched(model_lib, **patch):
                summary = runner.run(scene, progress=False).summary
            print(f"round {round_}, {name:>10}: {summary['particles']} disks, {args.precision}, "
                  f"{summary['particle_steps_per_second']:.3g} particle-steps/s, {summary['list_rebuilds']} rebuilds; "
                  f"load {os.getloadavg()[0]:.2f}", flush=True)
    return 0


def draw_runs(args) -> int:
    """Whole draws, each chunk count by turns (see the module's docstring)."""
    import json
    import os
    import shutil
    import tempfile
    import time

    from jaxdraw import cli
    from jaxdraw.engine import model as model_lib

    extra = ["--max-draws", str(args.max_draws)] if args.max_draws else []
    for round_ in range(args.repeats):
        for name, patch in variants(args.chunks).items():
            with tempfile.TemporaryDirectory() as tmp, ps._patched(model_lib, **patch):
                out = Path(tmp) / "draw"
                if args.resume:
                    shutil.copytree(args.resume, out)
                    argv = ["draw", "--out", str(out), "--resume", "--no-gif", "--no-progress", *extra]
                else:
                    argv = ["draw", "--scene", args.draw, "--out", str(out), "--no-gif", "--no-progress", *extra]
                t0 = time.perf_counter()
                code = cli.main(argv)
                wall = time.perf_counter() - t0
                summary = json.loads((out / "summary.json").read_text())
            paper, rate = summary["paper"], summary["particle_steps_per_second"]
            print(f"round {round_}, {name:>10}: exit {code}, {summary['particle_slots']} slots, "
                  f"{rate if rate is None else f'{rate:.3g}'} particle-steps/s, {wall:.1f} s, "
                  f"{summary['draws']} draws, {summary['steps']} steps, {paper['total_mass']:.1f} kg, top after "
                  f"draw {paper['top_draw']}; load {os.getloadavg()[0]:.2f}", flush=True)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--precision", default="float32", choices=["float32", "float64"])
    ap.add_argument("--chunks", type=int, nargs="+", default=[2, 4, 8, 16])
    ap.add_argument("--settle", type=int, default=6000)
    ap.add_argument("--inner", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=11)
    ap.add_argument("--whole", action="store_true", help="time whole runs by turns, not the step")
    ap.add_argument("--width-scale", type=float, default=1.0, help="the box this many times as wide")
    ap.add_argument("--draw", choices=["quick", "paper"], help="time whole draws of this scene by turns")
    ap.add_argument("--resume", type=Path, help="--draw: continue copies of this draw's checkpoint")
    ap.add_argument("--max-draws", type=int, default=None, help="--draw: end each draw after this many draws")
    args = ap.parse_args(argv)

    if args.whole:
        return whole_runs(args)
    if args.draw:
        return draw_runs(args)
    from jaxdraw.engine import interactions

    sim = ps.load(args.precision, 20000, args.width_scale)
    model, state, _ = ps.settle(sim.model, sim.params, sim.state, args.settle)
    fns = {name: (lambda m, *rest, k=patch["PAIR_CHUNKS"]: interactions.particle_interactions(
        m.replace(pair_chunks=k), *rest)) for name, patch in variants(args.chunks).items()}
    print(f"{args.precision}:", "\n".join(ps.ab_pair_interactions(model, sim.params, state, fns, args.inner,
                                                                 args.repeats)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
