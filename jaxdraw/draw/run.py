"""The paper's draw, stage by stage (section 2), as a library.

Nothing here reads or writes files: :class:`DrawRun` advances the engine and
keeps the host-side books; :mod:`jaxdraw.draw.output` writes results and figures, and
:mod:`jaxdraw.draw.checkpoints` checkpoints. The stages, on the scene of :func:`jaxdraw.draw.scenes.build_scene`:

1-4. Generation and deposition, trim, barrier, marked layers:
   :mod:`jaxdraw.draw.stages`, which also states the settling criterion.
5. The draw: wall 12 is removed; each disk whose centre passes below the
   drawpoint level is taken out by the sink and recorded (id, mass, time,
   initial position). Hang-ups are cleared (:mod:`jaxdraw.draw.hangup`) and
   the drawn mass is refilled with waste on the top surface
   (:mod:`jaxdraw.draw.filling`). The draw proceeds in draws of ``draw_interval``.
6. After each draw, the analyses of :mod:`jaxdraw.draw.analysis`: the draw column
   (height, boundary) from the drawn disks' initial positions, the barrier's
   profile with its Gaussian and parabola fits, the cavity and its shape.

The draw ends after a draw in which less than ``min_draw_mass`` flowed out
by itself (the mass hang-up clearing pulls out does not count: the flow has
stopped when only clearing still yields ore), when a barrier disk leaves
through the drawpoint, or after ``max_draws`` (:func:`~jaxdraw.draw.records.end_reason`).
The books (:class:`Particles`, :class:`Snapshot`, :class:`DrawRecord`) live in
:mod:`jaxdraw.draw.records`; this module re-exports them and the filling's
geometry, so that ``jaxdraw.draw.run`` stays the draw's one entry point.

Every stage runs on one compiled step: stages change only the state (material
ids, disks spawned or removed, bond state) and the parameters (stiffness
during relaxation, gravity, the drawpoint's removal time).

Masses are per the disks' thickness t [kg]; lengths [m], times [s].
"""

from __future__ import annotations

import dataclasses
import math
import time as _time
from typing import Callable, Iterator, Optional

import jax
import jax.numpy as jnp
import numpy as np

from jaxdraw.engine import simulate
from jaxdraw.engine.throughput import particle_steps_per_second
from jaxdraw.draw import analysis, filling, hangup, paper, stages
from jaxdraw.draw.filling import drop_heights, place_fill, surface_profile
from jaxdraw.draw.records import (H0_SOURCE, DrawError, DrawRecord, Particles, Snapshot, complete_records,
                                  disk_masses, end_reason, h0, on_host, setup_values)
from jaxdraw.draw.scenes import BARRIER, MATERIALS, ORE, WASTE, DrawSetup, Layout, build_scene

__all__ = [
    "DrawError",
    "Particles",
    "Snapshot",
    "DrawRecord",
    "DrawRun",
    "drop_heights",
    "place_fill",
    "surface_profile",
]

def build_simulation(layout: Layout):
    """The engine's simulation of a draw's layout (``simulate.build``), with every material of the
    draw counted for the time step, since fill of any material enters later: its ``model.dt`` is
    the step the draw takes."""
    return simulate.build(layout.scene, materials_for_fill=tuple(range(len(MATERIALS))))


class DrawRun:
    """The whole study on one compiled step, advanced by the host.

    ``DrawRun(setup)`` builds the scene (stage 1's generation) and the step;
    :meth:`prepare` runs stages 1-4 (:meth:`generate_and_deposit`,
    :meth:`trim`, :meth:`lay_barrier`, :meth:`settle`, :meth:`mark_layers`);
    :meth:`draw` runs one draw and returns its :class:`DrawRecord`;
    :meth:`draws` yields them until the end. All
    results are in :attr:`records`, :attr:`particles` and :attr:`snapshots`;
    :meth:`checkpoint` and :meth:`restore` carry a run across processes (the
    resumed run ends with the same results as an uninterrupted one).

    ``on_progress(info)``: called after every chunk with a dict (stage, draw,
    time [s], draw_time [s since the drawpoint opened], accumulated_mass [kg],
    particle_steps, run_seconds (stepping seconds of the whole run)).
    """

    def __init__(self, setup: DrawSetup, *, on_progress: Optional[Callable[[dict], None]] = None):
        t0 = _time.perf_counter()
        self.setup = setup
        self.layout: Layout = build_scene(setup)
        sim = build_simulation(self.layout)
        self.dt = float(sim.model.dt)
        self.dt_critical = float(sim.dt_critical)
        self.chunk_steps = int(round(setup.chunk_time / self.dt))
        self.base_params = sim.params
        self.runner = _runner(sim.model, sim.params, self.chunk_steps)
        self.state = simulate.remove(sim.model, sim.state, self.layout.barrier_slots)
        self.on_progress = on_progress
        n = self.layout.capacity
        self.slot_id = np.full(n, -1, np.int64)  # particle id in each slot, -1 where none
        self.particles = Particles()
        self.records: list[DrawRecord] = []
        self.snapshots: list[Snapshot] = []
        self.stage = "generated"
        self.steps = 0
        self.open_time = math.nan  # engine time when the drawpoint opened
        self.draw_steps = 0  # steps since the drawpoint opened
        self.pending_fill = 0.0  # kg drawn and not yet refilled
        self.fills = 0
        self.hangups = 0  # hang-ups cleared
        self.hangup_mass = 0.0  # kg pulled out by clearing them
        self.last_flow_steps = 0  # draw_steps when a disk last left
        self.stopped: Optional[str] = None
        # A draw paused between chunks (see draw): its number, next chunk and sums.
        self.partial: Optional[dict] = None
        self.stage_seconds: dict[str, float] = {"build": _time.perf_counter() - t0}
        self.stage_info: dict[str, dict] = {}
        self.particle_steps = 0
        # The engine's clocks and regrowths before this process (a resumed run).
        self.engine_before = dict(compile_seconds=0.0, run_seconds=0.0, regrowths=0)
        # False after a resume from a checkpoint that did not keep the engine's
        # clocks: the whole run's stepping time is then unknown.
        self.clocks_complete = True
        self._ore_mass = setup.ore_disk_mass()
        self._mgd = self._ore_mass * paper.GRAVITY * 2 * setup.ore_radius
        self._density = np.asarray([getattr(t, "density", 0.0) for t in setup.tables], float)

    # ------------------------------------------------------------ helpers

    @property
    def model(self) -> simulate.Model:
        return self.runner.model

    def _masses(self, material, radius) -> np.ndarray:
        return disk_masses(self._density, material, radius, self.setup.thickness)

    def _advance(self, stage: str, n_chunks: int = 1, params=None):
        """Advance n_chunks chunks of chunk_time; returns the last chunk's frames."""
        if params is not None:
            self.runner.params = params
        frames = None
        for _ in range(n_chunks):
            n_alive = int(np.sum(np.asarray(self.state.alive)))
            self.state, frames = self.runner.advance(self.state, 1)
            self.steps += self.chunk_steps
            if stage == "draw":
                self.draw_steps += self.chunk_steps
            self.particle_steps += n_alive * self.chunk_steps
            if self.on_progress is not None:
                self.on_progress(self.progress_info(stage))
        return frames

    def progress_info(self, stage: str) -> dict:
        drawn = self.particles.drawn
        return dict(stage=stage, draw=len(self.records) + (1 if stage == "draw" else 0),
                    time=self.steps * self.dt, draw_time=self.draw_steps * self.dt,
                    accumulated_mass=float(self.particles.mass[drawn & (self.particles.material != BARRIER)].sum()),
                    particle_steps=self.particle_steps, run_seconds=self.engine_totals()["run_seconds"])

    def engine_totals(self) -> dict:
        """Compile and stepping seconds and buffer regrowths of the whole run, across resumes."""
        r = self.runner
        b = self.engine_before
        return dict(compile_seconds=b["compile_seconds"] + r.compile_seconds,
                    run_seconds=b["run_seconds"] + r.run_seconds, regrowths=b["regrowths"] + r.regrowths)

    def _stepper(self, stage: str) -> stages.Step:
        """The stages' ``step(state, params) -> state``: one chunk of ``stage`` on this run."""
        def step(state, params):
            self.state = state
            self._advance(stage, 1, params)
            return self.state
        return step

    def _settle(self, stage: str, params) -> dict:
        """Advance until the settling criterion holds (or settle_time_max)."""
        # The kinetic energy on the engine's model as it is after each chunk (a regrowth replaces it).
        self.state, info = stages.settle(
            self.setup, self.state, params, self._stepper(stage),
            lambda p, state: stages.mean_kinetic_energy(self.model, p, state), self._mgd)
        return info

    def _timed(self, name, fn):
        t0 = _time.perf_counter()
        out = fn()
        self.stage_seconds[name] = self.stage_seconds.get(name, 0.0) + _time.perf_counter() - t0
        return out

    # ------------------------------------------------------------ stages 1-4

    def prepare(self) -> None:
        """Stages 1-4 (see :mod:`jaxdraw.draw.stages`)."""
        self.generate_and_deposit()
        self.trim()
        self.lay_barrier()
        self.settle()
        self.mark_layers()

    def _expect(self, stage: str, method: str):
        if self.stage != stage:
            raise DrawError(f"{method}: the run is at stage {self.stage!r}, not {stage!r}")

    def generate_and_deposit(self) -> None:
        """Stage 1: radius expansion without gravity, then deposition with Table 1."""
        self._expect("generated", "generate_and_deposit")
        self.state, self.stage_info["relax"] = self._timed("relax", lambda: stages.relax(
            self.setup, self.layout, self.state, self.base_params, self._stepper("relax")))
        self.stage_info["deposit"] = self._timed("deposit", lambda: self._settle("deposit", self.base_params))
        self.stage = "deposited"

    def trim(self) -> None:
        """Stage 2: delete the ore above ore_height; reset the ore to Table 2."""
        self._expect("deposited", "trim")
        self.state, self.stage_info["trim"] = self._timed(
            "trim", lambda: stages.trim(self.setup, self.layout, self.model, self.state))
        self.stage = "trimmed"

    def lay_barrier(self) -> None:
        """Stage 3: the bonded barrier laid on the surface (unloaded bonds)."""
        self._expect("trimmed", "lay_barrier")
        self.state = self._timed("barrier", lambda: stages.lay_barrier(self.setup, self.layout, self.model, self.state))
        self.stage = "barrier"

    def settle(self) -> None:
        """End of stage 3: the model with its barrier settles under Table 2."""
        self._expect("barrier", "settle")
        self.stage_info["barrier"] = self._timed("barrier", lambda: self._settle("barrier", self.base_params))
        self.stage = "settled"

    def mark_layers(self) -> None:
        """Stage 4: initial positions and marked layers; the run is ready to draw."""
        self._expect("settled", "mark_layers")
        self._timed("layers", self._mark_layers)
        self.stage = "ready"

    def _mark_layers(self):
        stages.mark_layers(self.setup, self.state, self.particles, self.slot_id, self._masses)
        self.initial_mass = float(self.particles.mass.sum())
        self._snapshot(0, "before the draw")

    # ------------------------------------------------------------ the draw

    def _open(self):
        """Stage 5 begins: wall 12 stops acting from now on."""
        self.open_time = float(self.state.time)
        self.draw_params = self._draw_params()
        # The stages before may have grown the pair list far past what the
        # draw needs; a smaller one steps faster, the run otherwise the same.
        self.state = self.runner.fit_buffers(self.state)
        self.stage = "drawing"

    def _draw_params(self):
        p = self.base_params
        return p.replace(wall_remove_at=p.wall_remove_at.at[self.layout.drawpoint - 1].set(self.open_time),
                         local_damping=jnp.asarray(self.setup.draw_damping, p.local_damping.dtype))

    def _collect(self, draw: int) -> tuple[float, int]:
        """Record the disks the sink took in the last chunk: (mass, barrier count)."""
        alive = np.asarray(self.state.alive)
        gone = np.flatnonzero((self.slot_id >= 0) & ~alive)
        if not len(gone):
            return 0.0, 0
        ids = self.slot_id[gone]
        removed = np.asarray(self.state.removed_time, float)[gone]
        host_time = self.draw_steps * self.dt
        # Engine time of removal, measured from the chunk's end, on the host's clock.
        t = host_time + (removed - float(self.state.time))
        p = self.particles
        if np.any(p.drawn[ids]):
            raise DrawError(f"particles {ids[p.drawn[ids]].tolist()} drawn twice")
        p.drawn_time[ids] = t
        p.drawn_draw[ids] = draw
        self.slot_id[gone] = -1
        barrier = int(np.sum(p.material[ids] == BARRIER))
        return float(p.mass[ids].sum()), barrier

    def _fill(self):
        """Synchronous filling: waste of the mass drawn since the last fill."""
        rng = np.random.default_rng([self.setup.seed, 1, self.fills])
        self.state, laid = filling.fill(self.setup, self.model, self.state, self.slot_id, self.particles,
                                        self.pending_fill, rng, self.draw_steps * self.dt, self._masses)
        if laid:
            self.pending_fill -= laid
            self.fills += 1

    def _snapshot(self, draw: int, label: str):
        alive = np.asarray(self.state.alive)
        slots = np.flatnonzero(alive & (self.slot_id >= 0))
        st, bonds = self.state, {}
        if self.model.bond_pairs is not None and st.bonds is not None:
            bonds = dict(bond_ids=self.slot_id[np.stack(self.model.bond_pairs, axis=1)],
                         bond_intact=np.asarray(st.bonds.intact), bond_normal_force=np.asarray(st.bonds.normal_force))
        self.snapshots.append(Snapshot(time=self.draw_steps * self.dt, draw=draw, ids=self.slot_id[slots].copy(),
                                       position=np.asarray(st.position, np.float32)[slots], label=label,
                                       velocity=np.asarray(st.velocity, np.float32)[slots],
                                       angular_velocity=np.asarray(st.angular_velocity, np.float32)[slots],
                                       **bonds))

    def draw(self, should_stop: Optional[Callable[[], bool]] = None) -> Optional[DrawRecord]:
        """One draw of draw_interval; returns its record (also in :attr:`records`).

        ``should_stop()`` is asked after every chunk: when it is true the draw
        pauses there and returns None, its progress kept in :attr:`partial`
        (and so in :meth:`checkpoint`); the next call goes on from that chunk,
        with the same arithmetic as a draw that never paused.
        """
        if self.stage not in ("ready", "drawing"):
            raise DrawError(f"draw: run prepare() first (the run is at stage {self.stage!r})")
        if self.stopped:
            raise DrawError(f"draw: the draw has ended ({self.stopped})")
        if self.stage == "ready":
            self._open()
        t0 = _time.perf_counter()
        s = self.setup
        p = self.partial or dict(number=len(self.records) + 1, chunk=0, mass=0.0, flowed=0.0, cleared=0.0,
                                 barrier=0)
        self.partial = None
        number = p["number"]
        every = s.chunks_per_draw // s.snapshots_per_draw
        for k in range(p["chunk"], s.chunks_per_draw):
            self._advance("draw", 1, self.draw_params)
            dm, db = self._collect(number)
            if dm > 0:
                self.last_flow_steps = self.draw_steps
                p["flowed"] += dm
            elif hangup.hung_up(s, (self.draw_steps - self.last_flow_steps) * self.dt):
                self.state, pulled = hangup.clear_hangup(s, self.layout, self.model, self.state, self.slot_id)
                if pulled:
                    self.hangups += 1
                    dm, db = self._collect(number)
                    self.hangup_mass += dm
                    p["cleared"] += dm
                    self.last_flow_steps = self.draw_steps
            p["mass"] += dm
            p["barrier"] += db
            self.pending_fill += dm
            if self.pending_fill >= s.fill_mass:
                self._fill()
            if (k + 1) % every == 0 and (k + 1) // every <= s.snapshots_per_draw:
                self._snapshot(number, f"draw {number}")
            p["chunk"] = k + 1
            if should_stop is not None and k + 1 < s.chunks_per_draw and should_stop():
                self.partial = p
                self.stage_seconds["draw"] = self.stage_seconds.get("draw", 0.0) + _time.perf_counter() - t0
                return None
        record = self._analyse(number, p["mass"], p["flowed"])
        self.records.append(record)
        self.stopped = end_reason(s, number, p["flowed"], p["cleared"], record.barrier_drawn)
        self.stage_seconds["draw"] = self.stage_seconds.get("draw", 0.0) + _time.perf_counter() - t0
        return record

    def draws(self) -> Iterator[DrawRecord]:
        """Yield each draw's record until the draw ends."""
        while not self.stopped:
            yield self.draw()

    # ------------------------------------------------------------ analyses

    def _analyse(self, number: int, draw_mass: float, flowed_mass: float) -> DrawRecord:
        s = self.setup
        p = self.particles
        alive, pos, rad, mat = on_host(self.state)
        in_model = alive & (self.slot_id >= 0)
        drawn = p.drawn
        ore_drawn = drawn & (p.material == ORE)
        top = s.outline.ore_height
        column = analysis.column_height(p.x0[ore_drawn], p.radius[ore_drawn], 0.0, top)
        d = 2 * s.ore_radius
        edges = np.arange(0.0, top + 0.5 * d, d)
        boundary = analysis.column_boundary(p.x0[ore_drawn], p.radius[ore_drawn], self.layout.drawpoint_x, edges)
        bslots = self.layout.barrier_slots[alive[self.layout.barrier_slots]]
        prof = analysis.barrier_profile(pos[bslots], rad[bslots])
        gauss = analysis.fit_gaussian_profile(prof.x, prof.y)
        parab = analysis.fit_parabola_bottom(prof.x, prof.y, gauss)
        ore_slots = np.flatnonzero(in_model & (mat == ORE))
        cav = analysis.cavity(pos[bslots], rad[bslots], pos[ore_slots], rad[ore_slots])
        waste = p.material == WASTE
        remaining = float(self._masses(mat[in_model], rad[in_model]).sum())
        return DrawRecord(
            draw=number,
            time=self.draw_steps * self.dt,
            draw_mass=draw_mass,
            accumulated_mass=float(p.mass[drawn & (p.material != BARRIER)].sum()),
            column_height=column,
            drawn_particles=int(drawn.sum()),
            alive_particles=int(in_model.sum()),
            filled_particles=int(waste.sum()),
            filled_mass=float(p.mass[waste].sum()),
            remaining_mass=remaining,
            barrier_drawn=int(np.sum(drawn & (p.material == BARRIER))),
            waste_drawn=int(np.sum(drawn & waste)),
            hangups=self.hangups,
            hangup_mass=self.hangup_mass,
            boundary=boundary,
            barrier_x=prof.x,
            barrier_y=prof.y,
            gaussian=gauss,
            parabola=parab,
            cavity=cav,
            steps=self.steps,
            flow_rate=draw_mass / s.draw_interval,
            barrier_sag=self._barrier_level() - float(np.min(prof.y)) if len(prof.y) else math.nan,
            flowed_mass=flowed_mass,
        )

    def _barrier_level(self) -> float:
        """The barrier's mean centre height at the start of the draw [m]."""
        p = self.particles
        return float(np.mean(p.x0[p.material == BARRIER, 1]))

    # ------------------------------------------------------------ checkpoints

    def checkpoint(self) -> dict:
        """Everything needed to go on: plain Python and numpy (for pickle)."""
        host = {k: v for k, v in vars(self).items() if k not in ("runner", "on_progress", "state", "layout", "base_params", "draw_params")}
        host["engine_before"] = self.engine_totals()
        return dict(
            setup=self.setup,
            model=self.model,
            state=jax.tree_util.tree_map(np.asarray, self.state),
            opened=self.stage == "drawing",
            host=host,
        )

    @classmethod
    def restore(cls, data: dict, *, on_progress=None, max_draws: Optional[int] = None) -> "DrawRun":
        """A run that continues from :meth:`checkpoint`'s data.

        max_draws: a new limit on the number of draws (the one setting a
        resumed run may change): a draw that ended at its old limit goes on
        to the new one; one that ended for another reason stays ended.
        """
        if max_draws is not None and max_draws != data["setup"].max_draws:
            if max_draws < 1:
                raise DrawError(f"max_draws must be at least 1, got {max_draws}")
            setup = dataclasses.replace(data["setup"], max_draws=max_draws)
            data = dict(data, setup=setup, host=dict(data["host"], setup=setup))
        run = cls(data["setup"], on_progress=on_progress)
        seconds = dict(run.stage_seconds)
        for k, v in data["host"].items():
            setattr(run, k, v)
        if "engine_before" not in data["host"]:
            run.clocks_complete = False
        run.stage_seconds["build"] = run.stage_seconds.get("build", 0.0) + seconds["build"]
        run.runner = _runner(data["model"], run.base_params, run.chunk_steps)
        run.state = simulate.complete_state(data["model"], jax.tree_util.tree_map(jnp.asarray, data["state"]))
        run.records = complete_records(run.records, run._barrier_level())
        if data["opened"]:
            run.draw_params = run._draw_params()
            run.state = run.runner.fit_buffers(run.state)  # as _open does
        if run.stopped and run.records and run.partial is None:
            last = run.records[-1]
            # Only the max_draws rule depends on the limit: re-ask it.
            again = end_reason(run.setup, last.draw, last.flowed_mass, 0.0, last.barrier_drawn)
            if again is None or again.startswith("max_draws"):
                run.stopped = again
        return run

    # ------------------------------------------------------------ summary

    def summary(self) -> dict:
        """Numbers of the run (SI units) for summary.json."""
        s = self.setup
        o = s.outline
        engine = self.engine_totals()
        return dict(
            scene=s.name,
            model_height=o.ore_height,
            model_width=o.width,
            H0=h0(s),
            H0_source=H0_SOURCE,
            drawpoint_half_width=o.drawpoint_half_width,
            drawpoint=self.layout.drawpoint,
            drawpoint_x=self.layout.drawpoint_x,
            mean_radius=s.ore_radius,
            barrier_radius=s.barrier_radius,
            barrier_disks=len(self.layout.barrier_slots),
            thickness=s.thickness,
            precision=s.precision,
            pair_law=simulate.law_in_use(self.model),
            dt=self.dt,
            dt_critical=self.dt_critical,
            steps=self.steps,
            draw_steps=self.draw_steps,
            simulated_time=self.steps * self.dt,
            draw_time=self.draw_steps * self.dt,
            particle_slots=self.layout.capacity,
            particle_steps=self.particle_steps,
            draws=len(self.records),
            stopped=self.stopped,
            initial_mass=getattr(self, "initial_mass", math.nan),
            setup=setup_values(s),
            stages=self.stage_info,
            stage_seconds=self.stage_seconds,
            wall_seconds=sum(v for k, v in self.stage_seconds.items() if k != "wall"),
            # The engine's clocks; None where a resume lost them (see clocks_complete).
            compile_seconds=engine["compile_seconds"] if self.clocks_complete else None,
            run_seconds=engine["run_seconds"] if self.clocks_complete else None,
            particle_steps_per_second=particle_steps_per_second(
                self.particle_steps, engine["run_seconds"] if self.clocks_complete else None),
            clocks_complete=self.clocks_complete,
            buffer_regrowths=engine["regrowths"],
            hangups=self.hangups,
            hangup_mass=self.hangup_mass,
        )


def _runner(model, params, chunk_steps: int) -> simulate.Runner:
    """One frame per chunk, with the runner's checks (overflow, non-finite
    values, escapes, energy growth)."""
    return simulate.Runner(model, params, chunk_steps, 1)
