"""The disk-pair law as jax.numpy (``xla``) against the compiled loop (``native``, jaxdraw.engine.native_pairs).

On the peer scene (``box2d.py``'s, ``--width-scale`` as there) after ``--settle`` steps, in one process,
interleaved round by round, wall and CPU time per step of:

* ``pairs``: the pair forces alone (contact inputs, the law, the sums onto the disks), evaluated
  ``--inner`` times in one compiled loop that carries the positions, so nothing is hoisted out of it;
* ``step``: the step without a rebuild (the lists as they are);
* ``rebuild``: a rebuild of the lists at the settled state, ``--inner`` in a row, each from the last
  one's lists (the disk pairs' search and history carry, which the compiled law's setting also
  compiles, jaxdraw.engine.native_lists, and the walls', which stay jax.numpy);
* ``run``: the run's own loop (``advance_steps``), rebuilds included;

for the jax.numpy law and search, the loops on all the threads XLA lends them, and the law's loop on
one thread. It checks
first that the two laws give the same forces to rounding, and prints how far 200 steps of each drift
apart (the chaos of a collapsing pile, not an error).

    python benchmarks/ab_pair_law.py [--width-scale 1] [--precision float32] [--settle 3000]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
for p in (str(HERE), str(HERE.parent)):
    if p not in sys.path:
        sys.path.insert(0, p)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width-scale", type=float, default=1.0, help="as box2d.py --scales (1: 7,332 disks)")
    ap.add_argument("--precision", choices=("float32", "float64"), default="float32")
    ap.add_argument("--settle", type=int, default=3000, help="settling steps before the timing")
    ap.add_argument("--inner", type=int, default=50, help="evaluations or steps per compiled call")
    ap.add_argument("--repeats", type=int, default=9, help="rounds of the interleaved timing")
    args = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp

    import profile_step as ps
    from jaxdraw.engine import native_pairs
    from jaxdraw.engine.interactions import particle_interactions
    from jaxdraw.engine.lists import rebuild_lists
    from jaxdraw.engine.rollout import advance_steps
    from jaxdraw.engine.step import contact_inputs, make_step

    reason = native_pairs.available()
    if reason is not None:
        print(f"the compiled loop is not available: {reason}", file=sys.stderr)
        return 1
    sim = ps.load(args.precision, 20000, args.width_scale)
    model, state, _ = ps.settle(sim.model.replace(pair_law="xla"), sim.params, sim.state, args.settle)
    params, inner = sim.params, args.inner

    def pairs(m):
        def run(p, s):
            def body(_, carry):
                x, acc = carry
                s2 = s.replace(position=x)
                table, mass, _, per_r2 = contact_inputs(m, p, s2)
                f, t, c = particle_interactions(m, table, s2, mass, per_r2)
                return x + 0 * f, acc + f.sum() + t.sum() + c.shear.sum()
            return jax.lax.fori_loop(0, inner, body, (s.position, jnp.zeros((), s.position.dtype)))
        return run

    def steps(m):
        step = make_step(m, rebuild=False)
        return lambda p, s: jax.lax.fori_loop(0, inner, lambda _, x: step(p, x), s)

    def rebuilds(m):
        return lambda p, s: jax.lax.fori_loop(0, inner, lambda _, x: rebuild_lists(m, x), s)

    def runs(m):
        return lambda p, s: advance_steps(m, p, s, inner)

    laws = {"xla": (model.replace(pair_law="xla"), None), "native": (model.replace(pair_law="native"), None),
            "native, 1 thread": (model.replace(pair_law="native"), 1)}
    fns = {}
    for law, (m, threads) in laws.items():
        native_pairs.MAX_THREADS = threads or 16  # read when the call is traced, below
        for part, make in (("pairs", pairs), ("step", steps), ("rebuild", rebuilds), ("run", runs)):
            f = jax.jit(make(m))
            jax.block_until_ready(f(params, state))  # traced and compiled now
            fns[f"{part} / {law}"] = f
    native_pairs.MAX_THREADS = 16

    def forces(m, p, s):
        table, mass, _, per_r2 = contact_inputs(m, p, s)
        return particle_interactions(m, table, s, mass, per_r2)

    # params and state as arguments: as constants, XLA would fold the jax.numpy law at compile time
    a = jax.jit(lambda p, s: forces(laws["xla"][0], p, s))(params, state)
    b = jax.jit(lambda p, s: forces(laws["native"][0], p, s))(params, state)
    scale = float(jnp.abs(a[0]).max())
    drift = {law: jax.jit(lambda s, m=m: advance_steps(m, params, s, 200))(state).position
             for law, (m, _) in list(laws.items())[:2]}
    res = ps.interleaved(fns, (params, state), args.repeats, {k: inner for k in fns})
    out = dict(disks=int(model.n), pairs=int(state.contacts.i.shape[0]), precision=args.precision,
               force_scale_N=scale, force_difference_N=float(jnp.abs(a[0] - b[0]).max()),
               shear_difference_N=float(jnp.abs(a[2].shear - b[2].shear).max()),
               positions_apart_after_200_steps_m=float(jnp.abs(drift["xla"] - drift["native"]).max()),
               load=os.getloadavg(), ms_per_step={k: dict(wall=r["wall"] * 1e3, wall_min=r["wall_min"] * 1e3,
                                                          cpu=r["cpu"] * 1e3) for k, r in res.items()})
    print(json.dumps({k: v for k, v in out.items() if k != "ms_per_step"}))
    for k, r in out["ms_per_step"].items():
        print(f"{k:28s} wall {r['wall']:.4f} ms (min {r['wall_min']:.4f}), CPU {r['cpu']:.4f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
