#!/usr/bin/env python3
"""Is a hand-written kernel faster than XLA's code for the pair law? One contact law three ways.

The pair force is most of a step (``profile_step.py``), and XLA's CPU backend
compiles it as a few dozen loops that recompute shared values. This script
measures what a plain compiled loop would gain, on the peer scene's settled
state (``profile_step.py``'s scene and settling):

* ``engine``: the engine's own pair force (``interactions.particle_interactions``:
  its contact law and its scatter onto the disks);
* ``jnp``: a linear spring-dashpot with Coulomb friction and a shear history
  (``pair_law_jnp`` below: a fixed damping coefficient, the contact point on
  the centre line at each disk's radius), written in jax.numpy with the
  engine's scatter (one segment sum per component and side);
* ``ffi``: the same arithmetic as ``jnp``, one C++ loop over the list
  (``pair_law_ffi.cc``, built here with ``g++ -O3 -march=native``) called
  through XLA's FFI (``jax.ffi.ffi_call``): one pass, no recomputation,
  the forces added straight onto the disks, on one thread.

Each runs ``--inner`` times in one compiled loop that carries the shear
history and the positions and sums every force and torque (so that nothing
is dropped as unused or hoisted out of the loop); the three are timed by
turns (``profile_step.interleaved``).
``jnp`` and ``ffi`` are checked against each other first.

    python benchmarks/ab_ffi_pair.py [--width-scale 1] [--settle 6000] [--inner 100] [--repeats 11]

Needs g++ and the XLA FFI headers that jaxlib ships (``jax.ffi.include_dir()``);
float32 only. The results are in ``benchmarks/README.md`` ("What was tried").
"""

from __future__ import annotations

import argparse
import ctypes
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
for p in (str(HERE), str(HERE.parent)):
    if p not in sys.path:
        sys.path.insert(0, p)

# A disk-disk contact of the peer scene's order: kn, ks [N/m], a damping coefficient [N s/m], mu, dt [s].
KN, KS, GN, MU, DT = 1e6, 5e5, 40.0, 0.5, 5e-5


def build_kernel(folder: Path) -> Path:
    """Compile pair_law_ffi.cc into a shared library in ``folder``."""
    import jax

    lib = folder / "libpair_law_ffi.so"
    cmd = ["g++", "-O3", "-march=native", "-std=c++17", "-shared", "-fPIC", "-w", f"-I{jax.ffi.include_dir()}",
           str(HERE / "pair_law_ffi.cc"), "-o", str(lib)]
    subprocess.run(cmd, check=True)
    return lib


def pair_law_jnp(x, v, w, r, i, j, s):
    """(force [N, 2], torque [N], new shear [P]); entries with j = N are empty."""
    import jax
    import jax.numpy as jnp

    f32 = jnp.float32
    n = r.shape[0]
    real = j < n
    jj = jnp.where(real, j, 0)
    dx, dy = x[jj, 0] - x[i, 0], x[jj, 1] - x[i, 1]
    ri, rj = r[i], r[jj]
    d2, rs = dx * dx + dy * dy, ri + rj
    touch = real & (d2 < rs * rs)
    d = jnp.sqrt(jnp.where(touch, d2, 1.0))
    nx, ny = dx / d, dy / d
    tx, ty = -ny, nx
    spin = w[jj] * rj + w[i] * ri
    rx, ry = v[jj, 0] - v[i, 0] - spin * tx, v[jj, 1] - v[i, 1] - spin * ty
    vn, vt = rx * nx + ry * ny, rx * tx + ry * ty
    fn = jnp.where(touch, jnp.maximum(f32(KN) * (rs - d) - f32(GN) * vn, 0.0), 0.0)
    cap = f32(MU) * fn
    sh = jnp.where(touch, jnp.clip(s - f32(KS) * vt * f32(DT), -cap, cap), 0.0)
    fx, fy = fn * nx + sh * tx, fn * ny + sh * ty
    jn = jnp.where(real, j, n)

    def on(values, index):
        return jax.ops.segment_sum(values, index, n)

    force = jnp.stack([on(fx, jn) - on(fx, i), on(fy, jn) - on(fy, i)], axis=-1)
    return force, -on(ri * sh, i) - on(rj * sh, jn), sh


def pair_law_ffi(x, v, w, r, i, j, s):
    import jax
    import jax.numpy as jnp
    import numpy as np

    n, p = r.shape[0], i.shape[0]
    out = (jax.ShapeDtypeStruct((n, 2), jnp.float32), jax.ShapeDtypeStruct((n,), jnp.float32),
           jax.ShapeDtypeStruct((p,), jnp.float32))
    return jax.ffi.ffi_call("pair_law", out)(x, v, w, r, i, j, s, kn=np.float32(KN), ks=np.float32(KS),
                                             gn=np.float32(GN), mu=np.float32(MU), dt=np.float32(DT))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width-scale", type=float, default=1.0, help="as box2d.py --scales (1: 7,332 disks)")
    ap.add_argument("--settle", type=int, default=6000, help="settling steps before the timing")
    ap.add_argument("--inner", type=int, default=100, help="pair-force evaluations per compiled call")
    ap.add_argument("--repeats", type=int, default=11, help="rounds of the interleaved timing")
    args = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp
    import numpy as np

    import profile_step as ps
    from jaxdraw.engine.interactions import particle_interactions
    from jaxdraw.engine.step import contact_inputs

    with tempfile.TemporaryDirectory() as tmp:
        lib = ctypes.cdll.LoadLibrary(str(build_kernel(Path(tmp))))
    jax.ffi.register_ffi_target("pair_law", jax.ffi.pycapsule(lib.PairLaw), platform="cpu")

    sim = ps.load("float32", 20000, args.width_scale)
    model, state, _ = ps.settle(sim.model, sim.params, sim.state, args.settle)
    n, c, f32 = model.n, state.contacts, jnp.float32
    disks = tuple(jnp.asarray(a, f32) for a in (state.position, state.velocity, state.angular_velocity, state.radius))
    i = jnp.where(c.i < n, c.i, 0).astype(jnp.int32)  # an empty entry: i = 0, j = N
    j = jnp.asarray(c.j, jnp.int32)
    shear = jnp.asarray(c.shear, f32)

    a, b = jax.jit(pair_law_jnp)(*disks, i, j, shear), jax.jit(pair_law_ffi)(*disks, i, j, shear)
    scale = float(jnp.abs(a[0]).max())
    print(f"{n} disks, {i.shape[0]} list entries, {int(np.sum(np.asarray(j) < n))} pairs; jnp against ffi: force "
          f"{float(jnp.abs(a[0] - b[0]).max()):.2e} N of {scale:.3g} N, torque {float(jnp.abs(a[1] - b[1]).max()):.2e} N m, "
          f"shear {float(jnp.abs(a[2] - b[2]).max()):.2e} N")

    k = args.inner

    # The inputs are arguments, not constants, and the positions move with the loop's sum (by zero times
    # it: XLA keeps a product with zero, which is NaN for an infinite sum), so that nothing of the law
    # is the same from one evaluation to the next and can be hoisted out of the loop.
    def looped(law):
        def run(x, v, w, r, i, j, s):
            def body(_, carry):
                x, s, acc = carry
                f, t, s = law(x, v, w, r, i, j, s)
                acc = acc + jnp.sum(f) + jnp.sum(t)
                return x + f32(0) * acc, s, acc
            return jax.lax.fori_loop(0, k, body, (x, s, f32(0)))
        return jax.jit(run)

    def engine(params, st):
        def body(_, carry):
            st, acc = carry
            table, mass, _, per_r2 = contact_inputs(model, params, st)
            f, t, contacts = particle_interactions(model, table, st, mass, per_r2)
            acc = acc + jnp.sum(f) + jnp.sum(t)
            return st.replace(contacts=contacts, position=st.position + f32(0) * acc), acc
        return jax.lax.fori_loop(0, k, body, (st, f32(0)))

    fns = {"engine": jax.jit(engine), "jnp": looped(pair_law_jnp), "ffi": looped(pair_law_ffi)}
    inputs = {"engine": (sim.params, state), "jnp": (*disks, i, j, shear), "ffi": (*disks, i, j, shear)}
    calls = {name: (lambda fn, a: (lambda: fn(*a)))(fns[name], inputs[name]) for name in fns}
    res = ps.interleaved(calls, (), args.repeats, {name: k for name in fns})
    print(f"load {os.getloadavg()[0]:.2f}; per evaluation, median (min-max) of {args.repeats} rounds:")
    for name, r in res.items():
        print(f"  {name:6s} wall {r['wall'] * 1e3:.4f} ms ({r['wall_min'] * 1e3:.4f}-{r['wall_max'] * 1e3:.4f}), "
              f"CPU {r['cpu'] * 1e3:.4f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
