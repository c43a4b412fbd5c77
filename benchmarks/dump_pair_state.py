#!/usr/bin/env python3
"""Write the inputs of the compiled pair law at a settled state of the peer scene, for ``pair_law_driver.cc``.

The scene of ``box2d.py`` (``--width-scale`` as there), run ``--settle`` steps, then its positions,
velocities, radii, masses, pair list, histories and pair table as raw arrays (``<name>.bin``, the
precision's floats and int32) into ``--out``, with ``layout.txt`` (disks, entries, precision, dt).

    python benchmarks/dump_pair_state.py --width-scale 4 --precision float32 --out out/pair_state_30k
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
for p in (str(HERE), str(HERE.parent)):
    if p not in sys.path:
        sys.path.insert(0, p)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width-scale", type=float, default=4.0)
    ap.add_argument("--precision", choices=("float32", "float64"), default="float32")
    ap.add_argument("--settle", type=int, default=3000)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)

    import jax.numpy as jnp
    import numpy as np

    import profile_step as ps
    from jaxdraw.engine.step import contact_inputs

    sim = ps.load(args.precision, 20000, args.width_scale)
    model, state, _ = ps.settle(sim.model, sim.params, sim.state, args.settle)
    if model.uniform_material is None or model.physics.rolling or model.physics.shear_dashpot:
        raise SystemExit("the driver runs the peer scene's law: one material, a normal dashpot only")
    table, mass, _, per_r2 = contact_inputs(model, sim.params, state)
    c = state.contacts
    arrays = dict(x=state.position, v=state.velocity, w=state.angular_velocity, r=state.radius, mass=mass,
                  i=c.i.astype(jnp.int32), j=c.j.astype(jnp.int32), shear=c.shear, roll=c.rolling,
                  table=jnp.stack([table.kn, table.ks, table.friction, table.rolling_resistance,
                                   table.normal_damping, table.shear_damping]),
                  mpr2=jnp.reshape(per_r2, (1,)), mat=state.material.astype(jnp.int32))
    args.out.mkdir(parents=True, exist_ok=True)
    for name, a in arrays.items():
        np.asarray(a).tofile(args.out / f"{name}.bin")
    (args.out / "layout.txt").write_text(f"{model.n} {c.i.shape[0]} {args.precision} {model.dt!r} "
                                         f"{model.n_materials} {model.uniform_material}\n")
    print(f"{model.n} disks, {c.i.shape[0]} entries, {args.precision}: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
