#!/usr/bin/env python3
"""A/B of two-core stepping for one simulation: the pair list split between two host devices.

The route of issue 12 that needs no migration of disks: the state stays
replicated, the pair list is cut in two halves along its length, each half's
contact law and scatter runs on its own XLA host device (``jax.shard_map``
over a mesh of two, ``--xla_force_host_platform_device_count=2``), and the
forces are summed across the two (``psum``); every device then integrates all
disks alike. The step is otherwise the project's own (``make_step``, no
rebuild inside the timed loop, as ``ab_split_pairs.py``).

The peer scene of ``box2d.py`` (float32 by default) is settled for
``--settle`` steps on one device, then the step is timed as it is and split
over two devices, ``--repeats`` interleaved rounds of ``--inner`` steps in one
compiled loop (``profile_step.interleaved``). Prints wall and CPU time per step
and how far the positions drift apart after ``--inner`` steps (the halves'
sums add in another order).

    python benchmarks/ab_two_devices.py [--precision float32] [--settle 6000] [--inner 100] [--width-scale 1]
"""

from __future__ import annotations

import os

# Two host devices must be asked for before JAX starts.
os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()

import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

HERE = Path(__file__).resolve().parent
for p in (str(HERE), str(HERE.parent)):
    if p not in sys.path:
        sys.path.insert(0, p)

import profile_step as ps  # noqa: E402


def split_pairs(whole, mesh):
    """``particle_interactions`` with the pair list split over ``mesh``'s axis ``"pairs"``."""
    import jax
    from jax.sharding import PartitionSpec as P

    def particle_interactions(model, table, state, mass, mass_per_r2=None):
        def local(contacts, table, rest, mass, mass_per_r2):
            part = rest.replace(contacts=contacts)
            f, t, new = whole(model, table, part, mass, mass_per_r2)
            return jax.lax.psum(f, "pairs"), jax.lax.psum(t, "pairs"), new

        rest = state.replace(contacts=None)
        return jax.shard_map(local, mesh=mesh, in_specs=(P("pairs"), P(), P(), P(), P()),
                             out_specs=(P(), P(), P("pairs")))(state.contacts, table, rest, mass, mass_per_r2)

    return particle_interactions


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--precision", default="float32", choices=["float32", "float64"])
    ap.add_argument("--settle", type=int, default=6000)
    ap.add_argument("--inner", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=11)
    ap.add_argument("--width-scale", type=float, default=1.0, help="the box this many times as wide (box2d.py --scales)")
    args = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax.sharding import Mesh

    from jaxdraw.engine import step as step_module
    from jaxdraw.engine.state import ContactList

    devices = jax.devices()
    if len(devices) < 2:
        raise SystemExit(f"two devices needed, JAX sees {len(devices)}")
    mesh = Mesh(np.array(devices[:2]), ("pairs",))
    sim = ps.load(args.precision, 20000, args.width_scale)
    model, state, _ = ps.settle(sim.model, sim.params, sim.state, args.settle)
    if state.contacts.i.shape[0] % 2:  # one empty entry more (j = N: dropped by the scatter)
        c = state.contacts
        pad = lambda a, v: jnp.concatenate([a, jnp.full((1,) + a.shape[1:], v, a.dtype)])  # noqa: E731
        state = state.replace(contacts=ContactList(pad(c.i, model.n), pad(c.j, model.n), pad(c.shear, 0),
                                                   pad(c.rolling, 0)))
    whole = step_module.particle_interactions
    variants = {"one device": whole, "two devices": split_pairs(whole, mesh)}
    print(f"{args.precision}:", "\n".join(ps.ab_pair_interactions(model, sim.params, state, variants, args.inner,
                                                                 args.repeats)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
