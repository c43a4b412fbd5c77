#!/usr/bin/env python3
"""Where the time of a step goes: the peer scene of ``box2d.py``, part by part.

The 7,332-disk scene of :mod:`box2d` (float32 by default) is run for
``--settle`` steps (the pile falls and settles; the rebuilds of those steps
are counted), and at the state reached the step and the rebuild are timed,
each call running ``--inner`` steps (or rebuilds) in one compiled loop so
that dispatch costs nothing, ``--repeats`` rounds in which every variant is
called once (interleaved, so that the machine's changing load falls on all
alike). Times are wall and process CPU time per step, median and min-max.

* The step's parts are timed inside the compiled step, as differences: the
  step against the same step with the pair force, the scatter of the pair
  forces onto the disks, the wall force or the compensated sums taken out
  (their forces zero, their history passed on); the step without any
  contact force is the rest (gravity, leapfrog, the state's bookkeeping).
  ``advance_steps`` (the run's loop) less the step is its check and its
  rebuilds of lists that moved (``advance_rebuilds`` of them per call).
* The rebuild's parts (cell sort, pair search, the pair list's history
  carry, the wall keep mask, the wall search, the wall list's carry) are
  sorts, scatters and searches that XLA does not fuse with each other, and
  are timed alone: each iteration of the loop makes its input depend on the
  last iteration's output (behind a condition XLA cannot decide), so that
  nothing is hoisted out of the loop, and the cost of that harness alone is
  subtracted.

XLA's cost analysis of the compiled step gives the floating-point
operations and bytes accessed per step, per disk.

``--trace STEPS`` instead runs the run's own loop (``advance_steps``, rebuilds
included) for STEPS steps under JAX's profiler and lists the compiled
program's operations (XLA's fusions, gathers, scatters, sorts and library
calls, as its CPU runtime executes them) by their time per step, from the
profiler's Perfetto trace: where the time goes without taking parts out.

Usage::

    python benchmarks/profile_step.py [--precision float32] [--settle 20000]
                                      [--repeats 7] [--inner 20] [--width-scale 1] [--json FILE]
    python benchmarks/profile_step.py --trace 200 [--settle 6000] [--width-scale 1] [--json FILE]

It prints a Markdown table; ``--json`` writes every number.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
for p in (str(HERE), str(REPO)):
    if p not in sys.path:
        sys.path.insert(0, p)

import box2d  # noqa: E402
import machine as host  # noqa: E402


def peer_scene(precision: str, steps: int, width_scale: float = 1.0):
    """The peer scene (``width_scale`` times as wide, as ``box2d.py --scales``) as a
    :class:`~jaxdraw.engine.scene.Scene`, read back from its scene file."""
    from jaxdraw.engine.scenefile import load_scene

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "box2d.toml"
        path.write_text(box2d.scene_to_toml(box2d.build_scene(steps, precision, width_scale)))
        return load_scene(path)


def load(precision: str, steps: int, width_scale: float = 1.0):
    """:func:`peer_scene` as a built :class:`~jaxdraw.engine.model.Simulation`."""
    from jaxdraw.engine import model as model_lib

    return model_lib.build(peer_scene(precision, steps, width_scale))


def settle(model, params, state, steps: int, chunk: int = 2000):
    """Run ``steps`` steps (growing any overflowing buffer); returns (model,
    state, seconds of stepping)."""
    import jax
    import jax.numpy as jnp

    from jaxdraw.engine.lists import grow
    from jaxdraw.engine.rollout import advance_steps

    done, seconds, fn, fn_model = 0, 0.0, None, None
    while done < steps:
        if fn_model is not model:
            fn, fn_model = jax.jit(lambda p, s, k, m=model: advance_steps(m, p, s, k)), model
        k = min(chunk, steps - done)
        fn(params, state, jnp.int32(0))  # compile outside the timing
        t0 = time.perf_counter()
        new = jax.block_until_ready(fn(params, state, jnp.int32(k)))
        seconds += time.perf_counter() - t0
        if int(new.lists.overflow):
            model, state = grow(model, state.replace(lists=state.lists.replace(
                overflow=new.lists.overflow, needed=new.lists.needed)))
            continue
        state, done = new, done + k
    return model, state, seconds


def _tie(args, last):
    """``args`` made to depend on ``last`` (a condition XLA cannot decide), so
    that no part of the loop body is hoisted out of the loop."""
    import jax
    import jax.numpy as jnp

    token = sum(jnp.ravel(x)[0].astype(jnp.float32) for x in jax.tree_util.tree_leaves(last))
    never = token == jnp.float32(-1.2345e-37)

    def one(x):
        x = jnp.asarray(x)
        return x ^ never if x.dtype == jnp.bool_ else jnp.where(never, x + 1, x)

    return jax.tree_util.tree_map(one, args)


def looped(part, inner: int):
    """``part(*args)`` run ``inner`` times inside one jitted call (module docstring)."""
    import jax

    def run(*args):
        shape = jax.eval_shape(part, *args)
        init = jax.tree_util.tree_map(lambda a: jax.numpy.zeros(a.shape, a.dtype), shape)
        return jax.lax.fori_loop(0, inner, lambda t, last: part(*_tie(args, last)), init)

    return jax.jit(run)


@contextlib.contextmanager
def _patched(module, **names):
    saved = {k: getattr(module, k) for k in names}
    for k, v in names.items():
        setattr(module, k, v)
    try:
        yield
    finally:
        for k, v in saved.items():
            setattr(module, k, v)


def _no_pair_force(model, table, state, mass, mass_per_r2=None):
    import jax.numpy as jnp

    return jnp.zeros_like(state.position), jnp.zeros_like(state.radius), state.contacts


def _no_wall_force(model, table, state, mass, remove_at, wall_force=False):
    import jax.numpy as jnp

    return jnp.zeros_like(state.position), jnp.zeros_like(state.radius), state.wall_contacts


def _no_pair_scatter(model, state, f, torques):
    import jax.numpy as jnp

    return jnp.zeros_like(state.position), jnp.zeros_like(state.radius)


def step_variants(model):
    """The step without a rebuild, and the same step with one part taken out
    (its forces zero, its history passed on): name -> ``step(params, state)``.
    The difference of two is what that part costs inside the compiled step."""
    from jaxdraw.engine import interactions
    from jaxdraw.engine import step as step_module

    def variant(m=model, **patches):
        def step(params, state):
            with _patched(step_module, **{k: v for k, v in patches.items() if hasattr(step_module, k)}), \
                    _patched(interactions, **{k: v for k, v in patches.items() if not hasattr(step_module, k)}):
                return step_module.make_step(m, rebuild=False)(params, state)

        return step

    out = {
        "step": variant(),
        "without pair force": variant(particle_interactions=_no_pair_force),
        "without pair scatter": variant(pair_forces_on_disks=_no_pair_scatter),
    }
    if model.walls is not None:
        out["without wall force"] = variant(wall_interactions=_no_wall_force)
        out["without contact forces"] = variant(particle_interactions=_no_pair_force,
                                                wall_interactions=_no_wall_force)
    if model.compensated:
        out["without compensated sums"] = variant(model.replace(compensated=False))
    return out


def stepped(step, steps: int):
    """``steps`` steps of ``step`` in one jitted call (each step feeds the next)."""
    import jax

    return jax.jit(lambda p, s: jax.lax.fori_loop(0, steps, lambda t, s: step(p, s), s))


def ab_pair_interactions(model, params, state, variants: dict, inner: int, repeats: int) -> list[str]:
    """A/B of ``particle_interactions`` stand-ins ({name: function}, the first the reference):
    the step without a rebuild, ``repeats`` interleaved rounds of ``inner`` steps per call
    (:func:`interleaved`). Returns printable lines: wall and CPU time per step, and how far
    each variant's positions lie from the first's after ``inner`` steps."""
    import jax.numpy as jnp

    from jaxdraw.engine import step as step_module

    def timed(patch):
        def step(p, s):
            with _patched(step_module, particle_interactions=patch):
                return step_module.make_step(model, rebuild=False)(p, s)
        return stepped(step, inner)

    fns = {name: timed(fn) for name, fn in variants.items()}
    first = next(iter(fns.values()))
    ref = first(params, state)
    res = interleaved(fns, (params, state), repeats, {k: inner for k in fns})
    pairs = int((state.contacts.j < model.n).sum())
    lines = [f"{model.n} disks, {pairs} pairs, {inner} steps per call, {repeats} rounds; load {host.load_average()}"]
    for name, v in res.items():
        drift = float(jnp.max(jnp.abs(fns[name](params, state).position - ref.position)))
        lines.append(f"{name:>12}: wall {v['wall'] * 1e3:.3f} ms ({v['wall_min'] * 1e3:.3f}-{v['wall_max'] * 1e3:.3f}), "
                     f"CPU {v['cpu'] * 1e3:.3f} ms; positions off by {drift:.2g} m")
    return lines


def rebuild_parts(model):
    """The parts of a rebuild, each a function of (params, state) timed alone
    (:func:`looped`)."""
    import jax.numpy as jnp

    from jaxdraw.engine import neighbors as nb
    from jaxdraw.engine.walls import listed_wall_gaps, wall_positions

    def cell_sort(params, state):
        cell = nb.cell_index(state.position, model.grid)
        return nb.cell_members(cell, state.alive, model.grid, return_count=True)

    def pair_search(params, state):
        return nb.particle_pairs(state.position, state.radius, state.alive, model.grid, model.skin,
                                 model.neighbor_capacity, return_counts=True)

    def pair_carry(params, state):
        c = state.contacts
        # the new list is the old one reversed: every key found, in another order
        return nb.carry_history(c.i, c.j, c.i[::-1], c.j[::-1], model.n, c.shear, c.rolling, n_i=model.n)

    table = {
        "cell sort": cell_sort,
        "pair search (with cell sort)": pair_search,
        "pair history carry": pair_carry,
    }
    if model.walls is not None:
        def keep_mask(params, state):
            a, b = wall_positions(model.walls, state.time, state.servo)
            wold = state.wall_contacts
            n_walls = model.walls.count
            oi, ok = jnp.minimum(wold.i, model.n - 1), jnp.minimum(wold.j, n_walls - 1)
            listed = listed_wall_gaps(model.walls, wold, state.position[oi], a, b, ok)
            held = (wold.j < n_walls) & (listed.side != 0) & (listed.gap < 0)
            return jnp.zeros((model.n + 1, n_walls + 1), bool).at[wold.i, wold.j].max(held)[:model.n, :n_walls]

        def wall_search(params, state):
            a, b = wall_positions(model.walls, state.time, state.servo)
            return nb.wall_pairs(state.position, state.radius, state.alive, a, b, model.walls.skip_start,
                                 model.skin, model.wall_capacity, return_count=True)

        def wall_carry(params, state):
            c = state.wall_contacts
            return nb.carry_history(c.i, c.j, c.i[::-1], c.j[::-1], model.walls.count, c.shear, c.rolling, c.side,
                                    n_i=model.n)

        table.update({"wall keep mask": keep_mask, "wall search": wall_search, "wall history carry": wall_carry})
    return table


def cost(fn, *args) -> dict:
    """XLA's cost analysis of ``fn`` compiled for ``args``: flops and bytes accessed."""
    import jax

    analysis = jax.jit(fn).lower(*args).compile().cost_analysis()
    if isinstance(analysis, list):
        analysis = analysis[0]
    return {k: float(analysis.get(k, float("nan"))) for k in ("flops", "transcendentals", "bytes accessed")}


def _summary(wall, cpu, per: int) -> dict:
    return dict(wall=statistics.median(wall) / per, wall_min=min(wall) / per, wall_max=max(wall) / per,
                cpu=statistics.median(cpu) / per, cpu_min=min(cpu) / per, cpu_max=max(cpu) / per)


def interleaved(fns: dict, args, repeats: int, per: dict) -> dict:
    """Time every function of ``fns`` once per round, ``repeats`` rounds (so
    that a change of the machine's load falls on all of them alike)."""
    import jax

    for fn in fns.values():
        jax.block_until_ready(fn(*args))  # compile
    wall = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            w0, c0 = time.perf_counter(), time.process_time()
            jax.block_until_ready(fn(*args))
            wall[name].append(time.perf_counter() - w0)
            cpu[name].append(time.process_time() - c0)
    return {k: _summary(wall[k], cpu[k], per[k]) for k in fns}


def profile(precision: str, settle_steps: int, repeats: int, inner: int, width_scale: float = 1.0) -> dict:
    import jax

    from jaxdraw.engine.lists import rebuild_lists
    from jaxdraw.engine.rollout import advance_steps

    sim = load(precision, box2d.DEFAULT_STEPS, width_scale)
    model, params, state = sim.model, sim.params, sim.state
    rebuilds0 = int(state.lists.rebuilds)
    model, state, seconds = settle(model, params, state, settle_steps)
    rebuilds = int(state.lists.rebuilds) - rebuilds0
    n = model.n
    out = dict(precision=precision, width_scale=width_scale, particles=n, settle_steps=settle_steps,
               settle_seconds=seconds,
               stepping_seconds_per_step=seconds / settle_steps,
               rebuilds=rebuilds, steps_per_rebuild=settle_steps / max(rebuilds, 1),
               pairs=int((state.contacts.j < n).sum()),
               wall_pairs=int((state.wall_contacts.j < model.walls.count).sum()) if model.walls else 0,
               neighbor_capacity=model.neighbor_capacity, wall_capacity=model.wall_capacity,
               inner=inner, repeats=repeats)
    fns = {name: stepped(fn, inner) for name, fn in step_variants(model).items()}
    fns["advance_steps"] = jax.jit(lambda p, s: advance_steps(model, p, s, inner))
    fns["rebuild"] = jax.jit(lambda p, s: jax.lax.fori_loop(0, inner, lambda t, s: rebuild_lists(model, s), s))
    fns["harness"] = looped(lambda p, s: s.time, inner)
    for name, fn in rebuild_parts(model).items():
        fns[name] = looped(fn, inner)
    out["advance_rebuilds"] = int(fns["advance_steps"](params, state).lists.rebuilds) - int(state.lists.rebuilds)
    out["times"] = interleaved(fns, (params, state), repeats, {k: inner for k in fns})
    out["cost_step"] = cost(step_variants(model)["step"], params, state)
    out["cost_step_without_pair_force"] = cost(step_variants(model)["without pair force"], params, state)
    out["machine"] = host.describe()
    out["source"] = host.git_source()
    out["jax_devices"] = [str(d) for d in jax.devices()]
    return out


def kind_of(name: str) -> str:
    """The kind of a compiled operation, from the name XLA gives it."""
    for kind in ("scatter", "gather", "sort", "ynn", "reduce-window", "reduce"):
        if kind in name:
            return kind
    return "while/cond" if name.startswith(("while", "cond")) else "loop fusion"


def trace(precision: str, settle_steps: int, steps: int, width_scale: float = 1.0, top: int = 25) -> dict:
    """The run's loop for ``steps`` steps under JAX's profiler: each compiled
    operation's time per step [s] (module docstring). Operations run about
    once per step are the step's; those run once per rebuild, the rebuild's."""
    import collections
    import gzip

    import jax

    from jaxdraw.engine.rollout import advance_steps

    sim = load(precision, box2d.DEFAULT_STEPS, width_scale)
    model, state, _ = settle(sim.model, sim.params, sim.state, settle_steps)
    run = jax.jit(lambda p, s: advance_steps(model, p, s, steps))
    jax.block_until_ready(run(sim.params, state))  # compile outside the trace
    with tempfile.TemporaryDirectory() as folder:
        t0 = time.perf_counter()
        with jax.profiler.trace(folder, create_perfetto_trace=True):
            out = jax.block_until_ready(run(sim.params, state))
        wall = time.perf_counter() - t0
        files = sorted(Path(folder).rglob("perfetto_trace.json.gz"))
        if not files:
            raise RuntimeError(f"the profiler wrote no Perfetto trace under {folder}")
        events = json.loads(gzip.open(files[0]).read())
    events = events["traceEvents"] if isinstance(events, dict) else events
    total, calls = collections.Counter(), collections.Counter()
    for e in events:
        name = e.get("name", "")
        if e.get("ph") == "X" and not name.startswith(("$", "ThunkExecutor", "end:")):
            total[name] += e.get("dur", 0) * 1e-6
            calls[name] += 1
    ops = [dict(name=k, kind=kind_of(k), calls=calls[k], seconds_per_step=v / steps) for k, v in total.most_common()]
    kinds = collections.Counter()
    for op in ops:
        if op["kind"] != "while/cond":  # the loops' own spans hold the operations inside them
            kinds[(op["kind"], "step" if op["calls"] >= steps else "rebuild")] += op["seconds_per_step"]
    return dict(precision=precision, width_scale=width_scale, particles=model.n, settle_steps=settle_steps, steps=steps,
                rebuilds=int(out.lists.rebuilds) - int(state.lists.rebuilds), wall_seconds_per_step=wall / steps,
                kinds=[dict(kind=k, per=per, seconds_per_step=v) for (k, per), v in kinds.most_common()],
                ops=ops[:top], machine=host.describe(), source=host.git_source())


def trace_report(r: dict) -> str:
    lines = [f"box2d peer scene, {r['particles']} disks, {r['precision']}; the run's loop traced for {r['steps']} "
             f"steps after {r['settle_steps']} ({r['rebuilds']} rebuilds in them); "
             f"{r['wall_seconds_per_step'] * 1e3:.3f} ms per step (wall) under the profiler",
             "", "| kind | run | us per step |", "|---|---|---:|"]
    lines += [f"| {k['kind']} | once per {k['per']} | {k['seconds_per_step'] * 1e6:.1f} |" for k in r["kinds"]]
    lines += ["", "| operation | kind | calls | us per step |", "|---|---|---:|---:|"]
    lines += [f"| {o['name']} | {o['kind']} | {o['calls']} | {o['seconds_per_step'] * 1e6:.1f} |" for o in r["ops"]]
    m = r["machine"]
    lines.append(f"\nload average {', '.join(f'{x:.2f}' for x in m['load_average'])}; {m['cpu_model']}; "
                 f"jax {m['jax']}; source {r['source']}")
    return "\n".join(lines)


def breakdown(r: dict) -> list[tuple]:
    """(part, of, ms, min-max ms, CPU ms, share) rows: the step's parts as
    differences of variants, the rebuild's timed alone."""
    t = r["times"]
    step, rebuild = t["step"], t["rebuild"]
    rows = []

    def row(name, group, wall, lo, hi, cpu, whole):
        rows.append((name, group, wall, lo, hi, cpu, 100 * cpu / whole))

    def less(name, without):
        if without in t:
            v = t[without]
            row(name, "step", step["wall"] - v["wall"], step["wall_min"] - v["wall_max"],
                step["wall_max"] - v["wall_min"], step["cpu"] - v["cpu"], step["cpu"])

    row("step (no rebuild)", "step", step["wall"], step["wall_min"], step["wall_max"], step["cpu"], step["cpu"])
    less("pair force (gathers, law, scatter)", "without pair force")
    less("of which the scatter onto disks (with the force arithmetic only it needs)", "without pair scatter")
    less("wall force", "without wall force")
    less("compensated sums (Kahan)", "without compensated sums")
    if "without contact forces" in t:
        v = t["without contact forces"]
        row("the rest: gravity, leapfrog, bookkeeping", "step", v["wall"], v["wall_min"], v["wall_max"], v["cpu"],
            step["cpu"])
    a = t["advance_steps"]
    # advance_steps rebuilds where the state has moved (out["advance_rebuilds"] times in its steps):
    # a rebuild of lists that moved, dearer than the repeated rebuilds of one state timed below.
    rows.append((f"the run's loop less the step: its {r['advance_rebuilds']} rebuild(s) of moved lists, the check",
                 "step", a["wall"] - step["wall"], a["wall_min"] - step["wall_max"],
                 a["wall_max"] - step["wall_min"], a["cpu"] - step["cpu"], 100 * (a["cpu"] - step["cpu"]) / step["cpu"]))
    row("rebuild", "rebuild", rebuild["wall"], rebuild["wall_min"], rebuild["wall_max"], rebuild["cpu"], rebuild["cpu"])
    h = t["harness"]
    for name in ("cell sort", "pair search (with cell sort)", "pair history carry", "wall keep mask", "wall search",
                 "wall history carry"):
        if name in t:
            v = t[name]
            row(name, "rebuild", v["wall"] - h["wall"], v["wall_min"] - h["wall"], v["wall_max"] - h["wall"],
                v["cpu"] - h["cpu"], rebuild["cpu"])
    return rows


def report(r: dict) -> str:
    t = r["times"]
    step, rebuild = t["step"]["cpu"], t["rebuild"]["cpu"]
    amortised = rebuild / r["steps_per_rebuild"]
    lines = [
        f"box2d peer scene, {r['particles']} disks, {r['precision']}; parts timed at the state after "
        f"{r['settle_steps']} steps ({r['pairs']} listed pairs, {r['wall_pairs']} listed wall pairs)",
        f"{r['rebuilds']} rebuilds in those {r['settle_steps']} steps (one per {r['steps_per_rebuild']:.1f} steps); "
        f"stepping took {r['stepping_seconds_per_step'] * 1e3:.3f} ms per step (wall) over them",
        "",
        "| part | of | ms per call (median wall) | min-max | CPU ms (median) | share (CPU) |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for name, group, wall, lo, hi, cpu, share in breakdown(r):
        lines.append(f"| {name} | {group} | {wall * 1e3:.3f} | {lo * 1e3:.3f} to {hi * 1e3:.3f} | {cpu * 1e3:.3f} "
                     f"| {share:.0f} % |")
    c, cp = r["cost_step"], r["cost_step_without_pair_force"]
    n = r["particles"]
    lines += [
        "",
        f"rebuilds amortised: {amortised * 1e3:.3f} ms (CPU) per step, {100 * amortised / (step + amortised):.0f} % "
        f"of a step with its share of rebuilds ({(step + amortised) * 1e3:.3f} ms)",
        f"each timed call runs {r['inner']} steps (or parts); {r['repeats']} rounds, interleaved; "
        f"advance_steps rebuilt {r['advance_rebuilds']} times in its {r['inner']} steps",
        f"XLA cost analysis of one step (no rebuild): {c['flops'] / n:.0f} flop, {c['transcendentals'] / n:.1f} "
        f"transcendentals and {c['bytes accessed'] / n:.0f} bytes accessed per disk; without the pair force "
        f"{cp['flops'] / n:.0f} flop, {cp['bytes accessed'] / n:.0f} bytes",
        f"load average {', '.join(f'{x:.2f}' for x in r['machine']['load_average'])}; {r['machine']['cpu_model']}; "
        f"jax {r['machine']['jax']}; source {r['source']}",
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--precision", default="float32", choices=("float32", "float64"))
    ap.add_argument("--settle", type=int, default=box2d.DEFAULT_STEPS, help="steps run before the parts are timed")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--inner", type=int, default=20, help="calls of a part inside one timed call")
    ap.add_argument("--width-scale", type=float, default=1.0,
                    help="the scene this many times as wide (box2d.py --scales: 4 gives ~30k disks, 16 ~120k)")
    ap.add_argument("--trace", type=int, metavar="STEPS",
                    help="instead: each compiled operation's time per step over STEPS steps of the run's loop")
    ap.add_argument("--json", type=Path, help="write every number here")
    args = ap.parse_args(argv)
    if args.trace:
        r = trace(args.precision, args.settle, args.trace, args.width_scale)
        print(trace_report(r))
    else:
        r = profile(args.precision, args.settle, args.repeats, args.inner, args.width_scale)
        print(report(r))
    if args.json:
        args.json.write_text(json.dumps(r, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
