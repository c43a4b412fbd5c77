#!/usr/bin/env python3
"""A/B of one idea for the step: the pair list cut into K static chunks, each its own chain of contact law
and scatter, so that XLA's CPU runtime may run the chains side by side (benchmarks/README.md, "What was
tried"). Not kept; this script reruns the measurement.

The peer scene of ``box2d.py`` (float32 by default) is settled for ``--settle`` steps, then the step
without a rebuild is timed as it is and with each ``--chunks`` count, ``--repeats`` interleaved rounds of
``--inner`` steps in one compiled loop (``profile_step.interleaved``). Prints wall and CPU time per step
and how far the positions drift apart after ``--inner`` steps (another order of summation).

With ``--whole``, whole runs instead: the scene's 20,000 steps from its start (the pile's collapse,
rebuilds included), one chain and each ``--chunks`` count by turns in one process, ``--repeats``
rounds; prints particle-steps per second and rebuilds of each run. ``--width-scale`` widens the box
as ``box2d.py --scales`` does.

    python benchmarks/ab_split_pairs.py [--precision float32] [--chunks 2 4 8 16] [--settle 6000]
    python benchmarks/ab_split_pairs.py --whole [--chunks 4] [--repeats 3] [--width-scale 1]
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


def chunked(k: int, whole):
    """``particle_interactions`` over the pair list cut into k static chunks, their forces summed."""
    import jax.numpy as jnp

    from jaxdraw.engine.state import ContactList

    def particle_interactions(model, table, state, mass, mass_per_r2=None):
        c = state.contacts
        size = c.i.shape[0]
        edges = [round(size * q / k) for q in range(k + 1)]
        force = torque = None
        parts = []
        for a, b in zip(edges[:-1], edges[1:]):
            part = state.replace(contacts=ContactList(c.i[a:b], c.j[a:b], c.shear[a:b], c.rolling[a:b]))
            f, t, new = whole(model, table, part, mass, mass_per_r2)
            force, torque = (f, t) if force is None else (force + f, torque + t)
            parts.append(new)
        joined = ContactList(*(jnp.concatenate([getattr(p, n) for p in parts]) for n in ("i", "j", "shear", "rolling")))
        return force, torque, joined

    return particle_interactions


def whole_runs(args) -> int:
    """Whole runs of the scene, one chain and each chunk count by turns (see the module's docstring)."""
    import os

    from jaxdraw.engine import runner
    from jaxdraw.engine import step as step_module

    scene = ps.peer_scene(args.precision, 20000, args.width_scale)
    whole = step_module.particle_interactions
    variants = {"one chain": whole, **{f"{k} chunks": chunked(k, whole) for k in args.chunks}}
    for round_ in range(args.repeats):
        for name, fn in variants.items():
            with ps._patched(step_module, particle_interactions=fn):
                summary = runner.run(scene, progress=False).summary
            print(f"round {round_}, {name:>10}: {summary['particles']} disks, {args.precision}, "
                  f"{summary['particle_steps_per_second']:.3g} particle-steps/s, {summary['list_rebuilds']} rebuilds; "
                  f"load {os.getloadavg()[0]:.2f}", flush=True)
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
    args = ap.parse_args(argv)

    from jaxdraw.engine import step as step_module

    if args.whole:
        return whole_runs(args)
    sim = ps.load(args.precision, 20000, args.width_scale)
    model, state, _ = ps.settle(sim.model, sim.params, sim.state, args.settle)
    whole = step_module.particle_interactions
    variants = {"one chain": whole, **{f"{k} chunks": chunked(k, whole) for k in args.chunks}}
    print(f"{args.precision}:", "\n".join(ps.ab_pair_interactions(model, sim.params, state, variants, args.inner,
                                                                 args.repeats)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
