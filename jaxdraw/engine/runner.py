"""The host side of a run: the chunked loop, its checks, and :func:`run`.

* :class:`Runner` advances a state frame by frame: it scans in chunks, grows
  any overflowing buffer and redoes the chunk, and stops with a clear
  :class:`~jaxdraw.engine.model.SimulationError` on non-finite values, disks
  leaving the domain, or energy growth.
* :func:`run` runs a scene for its duration and records a frame every output
  interval (:class:`RunResult`); between chunks it reports a
  :class:`RunProgress` (for checkpoints), can stop (:class:`RunStopped`), and
  resumes from a progress with the same result as a run that never stopped.
"""

from __future__ import annotations

import dataclasses
import math
import time as _time
from typing import Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np

from jaxdraw.engine.energy import energy_budget_fn, gravitational_energy, kinetic_energy
from jaxdraw.engine.lists import fit, grow
from jaxdraw.engine.model import Model, Simulation, SimulationError, build
from jaxdraw.engine.native_pairs import law_in_use
from jaxdraw.engine.neighbors import Overflow
from jaxdraw.engine.contacts import contact_report, frame_contacts
from jaxdraw.engine.history import HistoryTable, columns, history_table, make_sampler
from jaxdraw.engine.rollout import Frame, concat_frames, make_advance
from jaxdraw.engine.scene import Scene, SceneError
from jaxdraw.engine.state import Params, State
from jaxdraw.engine.throughput import particle_steps_per_second


@dataclasses.dataclass(frozen=True)
class RunResult:
    """Frames of a run (F frames, N particle slots) and its summary."""

    time: np.ndarray  # [F]
    position: np.ndarray  # [F, N, 2]
    velocity: np.ndarray  # [F, N, 2] (half-step velocities)
    angular_velocity: np.ndarray  # [F, N]
    alive: np.ndarray  # [F, N]
    kinetic_energy: np.ndarray  # [F]
    radius: np.ndarray  # [N]
    removed_time: np.ndarray  # [N], NaN if never removed
    state: State
    simulation: Simulation
    summary: dict
    # Recorded only when asked: the scene's [[history]] (jaxdraw.engine.history);
    # with record_contacts, each frame's touching contacts (a FrameContacts per
    # frame, jaxdraw.engine.contacts) and bond state (BondState of [F, B] arrays).
    history: Optional[HistoryTable] = None
    contacts: Optional[list] = None
    bonds: Optional[object] = None
    # Where the scene has servo walls: each frame's servo offsets [F, S] [m].
    servo_offset: Optional[np.ndarray] = None


def check_state(model: Model, state: State, margin: float):
    """Raise SimulationError on non-finite values or alive disks outside the domain."""
    alive = np.asarray(state.alive)
    pos = np.asarray(state.position)
    vel = np.asarray(state.velocity)
    t = float(state.time)
    bad = alive & ~(np.all(np.isfinite(pos), axis=1) & np.all(np.isfinite(vel), axis=1))
    if bad.any():
        ids = np.flatnonzero(bad)
        raise SimulationError(f"non-finite position or velocity at t = {t:.6g} s for particles {_ids(ids)}")
    xmin, ymin, xmax, ymax = model.domain
    out = alive & ((pos[:, 0] < xmin - margin) | (pos[:, 0] > xmax + margin) | (pos[:, 1] < ymin - margin) | (pos[:, 1] > ymax + margin))
    if out.any():
        ids = np.flatnonzero(out)
        raise SimulationError(
            f"particles {_ids(ids)} left the domain {model.domain} at t = {t:.6g} s "
            f"(first at {pos[ids[0]].tolist()}); enlarge [simulation] domain or check walls and time step"
        )


def _last_values(history: dict, width: int) -> np.ndarray:
    """[H] each column's latest sampled value in frames' history rows (NaN: none yet)."""
    values = history["values"].reshape(-1, width)
    sampled = history["sampled"].reshape(-1, width)
    out = np.full(width, np.nan)
    for k in range(width):
        hit = np.flatnonzero(sampled[:, k])
        if len(hit):
            out[k] = values[hit[-1], k]
    return out


def _ids(ids, most=10):
    text = ", ".join(str(i) for i in ids[:most])
    return text + (f" and {len(ids) - most} more" if len(ids) > most else "")


class Runner:
    """Advance a state frame by frame on the host.

    Chunks of ``frames_per_chunk`` frames run as one compiled scan. After each
    chunk the runner checks the overflow bits: on overflow it grows the
    buffers, recompiles and redoes the chunk from its start, so no contact is
    ever lost; then it checks for non-finite values and escaped disks. The
    model (capacities) may grow, so read ``runner.model`` after a run.
    ``params`` may be replaced between calls (same structure, no recompile).

    Energy check: a run cannot gain energy unless walls move. At the start of
    each ``advance`` the runner takes the budget B = kinetic + gravitational +
    elastic (contact springs) energy; when a frame's kinetic + gravitational
    energy exceeds B by more than ``energy_tolerance`` x (|B| + the kinetic
    scale m g d of the disks), the run stops with a SimulationError that says
    so: the usual cause is a time step above the stable one.
    """

    def __init__(self, model: Model, params: Params, steps_per_frame: int, frames_per_chunk: int,
                 max_regrowths: int = 20, energy_tolerance: float = 0.5, *, history=(), contacts: bool = False):
        self.model = model
        # What the frames record beyond the state (jaxdraw.engine.rollout.make_advance).
        self.history = tuple(history)
        self.contacts = contacts
        self.params = params
        self.steps_per_frame = int(steps_per_frame)
        self.frames_per_chunk = int(frames_per_chunk)
        self.max_regrowths = max_regrowths
        self.energy_tolerance = energy_tolerance
        self.regrowths = 0
        self.compile_seconds = 0.0
        self.run_seconds = 0.0
        self._compiled = None
        self._signature = None
        self._budget = None

    def _advance_fn(self, state: State):
        signature = (self.model, jax.tree_util.tree_structure((self.params, state)),
                     tuple(np.shape(x) for x in jax.tree_util.tree_leaves(state)))
        if self._compiled is None or signature != self._signature:
            t0 = _time.perf_counter()
            fn = jax.jit(make_advance(self.model, self.steps_per_frame, self.frames_per_chunk,
                                      sampler=make_sampler(self.model, self.history), contacts=self.contacts))
            self._compiled = fn.lower(self.params, state, jnp.int32(self.frames_per_chunk)).compile()
            self._signature = signature
            self.compile_seconds += _time.perf_counter() - t0
        return self._compiled

    def fit_buffers(self, state: State) -> State:
        """The state with its disk-pair list cut where it is far larger than
        the run has needed (:func:`jaxdraw.engine.lists.fit`; the run goes on
        bit for bit as before); :attr:`model` takes the new capacity."""
        self.model, state = fit(self.model, state)
        return state

    def energy_budget(self, state: State) -> tuple[float, float]:
        """(B, m g d) of ``state``: the energy available and the kinetic scale [J] (class docstring)."""
        if self._budget is None or self._budget[0] is not self.model:
            self._budget = (self.model, energy_budget_fn(self.model))
        return tuple(float(v) for v in self._budget[1](self.params, state))

    def advance(self, state: State, n_frames: int, on_chunk: Optional[Callable[[State, int], None]] = None,
                budget: Optional[tuple[float, float]] = None):
        """Run ``n_frames`` frames; returns (state, Frame of numpy arrays [n_frames, ...]).

        budget: the energy check's (B, m g d) (:meth:`energy_budget`) when the
        frames continue a run begun earlier; by default, that of ``state``.
        """
        records = []
        done = 0
        check_energy = self.energy_tolerance is not None and self.model.max_wall_speed == 0
        if check_energy:
            budget, allowance = budget if budget is not None else self.energy_budget(state)
        while done < n_frames:
            todo = min(self.frames_per_chunk, n_frames - done)
            advance = self._advance_fn(state)
            t0 = _time.perf_counter()
            new_state, frames = advance(self.params, state, jnp.int32(todo))
            jax.block_until_ready(new_state)
            self.run_seconds += _time.perf_counter() - t0
            overflow = new_state.lists.overflow
            if int(overflow):
                self.regrowths += 1
                if self.regrowths > self.max_regrowths:
                    raise SimulationError(f"buffers kept overflowing after {self.max_regrowths} regrowths: "
                                          f"{Overflow(int(overflow)).describe()}")
                lists = state.lists.replace(overflow=overflow, needed=new_state.lists.needed)
                self.model, state = grow(self.model, state.replace(lists=lists))
                continue
            frames = jax.tree_util.tree_map(lambda a: np.asarray(a)[:todo], frames)
            if frames.contacts is not None:
                frames = dataclasses.replace(frames, contacts=frame_contacts(frames.contacts, frames.position))
            if check_energy:
                energy = frames.kinetic_energy + frames.gravitational_energy
                limit = budget + self.energy_tolerance * (abs(budget) + allowance)
                grew = ~(energy <= limit)  # NaN counts as growth
                if np.any(grew):
                    k = int(np.argmax(grew))
                    t = float(state.time) + (k + 1) * self.steps_per_frame * self.model.dt
                    raise SimulationError(
                        f"energy grew at t = {t:.6g} s: kinetic + gravitational {energy[k]:.6g} J against "
                        f"{budget:.6g} J available at the start; the time step dt = {self.model.dt:.3e} s "
                        "is likely above the stable one (use dt = \"auto\")"
                    )
            check_state(self.model, new_state, 0.0)
            records.append(frames)
            state = new_state
            done += todo
            if on_chunk is not None:
                on_chunk(state, todo)
        if records:
            frames = concat_frames(records)
        else:
            frames = None
        return state, frames


@dataclasses.dataclass
class RunProgress:
    """Where a :func:`run` stands between two chunks: everything needed to go on.

    frames: the frames recorded so far (the initial one first), each a
    :class:`~jaxdraw.engine.rollout.Frame` of numpy arrays [k, ...];
    frames_done of n_frames; budget: the energy check's (B, m g d) at the
    start; particle_steps: disk-steps so far (:mod:`jaxdraw.engine.throughput`);
    the engine's clocks and regrowths so far.
    """

    model: Model
    state: State
    frames: list
    frames_done: int
    n_frames: int
    budget: Optional[tuple]
    particle_steps: int = 0
    compile_seconds: float = 0.0
    run_seconds: float = 0.0
    regrowths: int = 0
    wall_seconds: float = 0.0
    record_contacts: bool = False


class RunStopped(Exception):
    """:func:`run` stopped between chunks because ``should_stop()`` said so; ``progress`` resumes it."""

    def __init__(self, progress: RunProgress):
        super().__init__(f"stopped after frame {progress.frames_done} of {progress.n_frames}")
        self.progress = progress


def run(scene: Scene, *, progress: Optional[bool] = None, chunk_steps: int = 2000, max_regrowths: int = 20,
        resume: Optional[RunProgress] = None, on_chunk: Optional[Callable[[RunProgress], None]] = None,
        should_stop: Optional[Callable[[], bool]] = None, record_contacts: bool = False) -> RunResult:
    """Run a scene for its duration and record a frame every output interval.

    After every chunk ``on_chunk(progress)`` is called with a
    :class:`RunProgress` (a caller saves checkpoints from it), and
    ``should_stop()`` asked: if true the run raises :class:`RunStopped`.
    ``resume``: a progress of the same scene to go on from; the run then ends
    with the same frames and state as one that never stopped.

    The scene's histories (``scene.history``) are sampled in the compiled
    loop and returned as ``RunResult.history``, their latest values shown in
    the progress bar where there are at most three columns;
    ``record_contacts``: keep each frame's contact forces and bond state
    (``RunResult.contacts``, ``RunResult.bonds``).
    """
    from tqdm.auto import tqdm

    t_start = _time.perf_counter()
    sim = build(scene)
    model, params, state = sim.model, sim.params, sim.state
    if not scene.duration > 0:
        raise SceneError("simulation.duration", "must be positive")
    steps_total = max(1, int(math.ceil(scene.duration / model.dt - 1e-9)))
    interval = scene.output_interval if scene.output_interval > 0 else scene.duration
    steps_per_frame = max(1, min(steps_total, int(round(interval / model.dt))))
    n_frames = int(math.ceil(steps_total / steps_per_frame))
    steps_total = n_frames * steps_per_frame
    frames_per_chunk = max(1, min(n_frames, chunk_steps // steps_per_frame))
    specs = tuple(scene.history)
    try:
        sampler = make_sampler(model, specs)
    except ValueError as err:
        raise SceneError("history", str(err)) from None
    if resume is None:
        extra = {}
        if sampler is not None:
            rows = sampler.max_rows(steps_per_frame)
            first_row = np.asarray(jax.jit(sampler)(params, state))
            extra["history"] = dict(step=np.full((1, rows), -1, np.int32), values=np.zeros((1, rows, sampler.width)),
                                    sampled=np.zeros((1, rows, sampler.width), bool))
            extra["history"]["step"][0, 0] = 0  # every entry samples the start
            extra["history"]["values"][0, 0] = first_row
            extra["history"]["sampled"][0, 0] = True
        if record_contacts:
            report = jax.tree_util.tree_map(lambda a: np.asarray(a)[None], jax.jit(
                lambda p, s: contact_report(model, p, s))(params, state))
            extra["contacts"] = frame_contacts(report, np.asarray(state.position)[None])
            extra["bonds"] = jax.tree_util.tree_map(lambda a: np.asarray(a)[None], state.bonds)
        if state.servo is not None:
            extra["servo"] = np.asarray(state.servo.offset)[None]
        first = Frame(*(np.asarray(a)[None] for a in (state.position, state.velocity, state.angular_velocity,
                                                      state.alive)),
                      np.asarray(kinetic_energy(model, params, state))[None],
                      np.asarray(gravitational_energy(model, params, state))[None], **extra)
        at = RunProgress(model=model, state=state, frames=[first], frames_done=0, n_frames=n_frames, budget=None,
                         record_contacts=record_contacts)
    else:
        if resume.n_frames != n_frames:
            raise SimulationError(f"the checkpoint is of a run of {resume.n_frames} frames, this scene has "
                                  f"{n_frames}")
        if resume.record_contacts != record_contacts:
            raise SimulationError("the checkpoint was written " + ("with" if resume.record_contacts else "without")
                                  + " contact forces recorded (--vtk, --contacts); resume it the same way")
        at = dataclasses.replace(resume, frames=list(resume.frames))
    runner = Runner(at.model, params, steps_per_frame, frames_per_chunk, max_regrowths, history=specs,
                    contacts=record_contacts)
    runner.compile_seconds, runner.run_seconds, runner.regrowths = at.compile_seconds, at.run_seconds, at.regrowths
    state = at.state
    if at.budget is None and runner.energy_tolerance is not None and at.model.max_wall_speed == 0:
        at.budget = runner.energy_budget(state)
    show = progress if progress is not None else n_frames * steps_per_frame * model.n > 5e7
    bar = tqdm(total=steps_total, initial=at.frames_done * steps_per_frame, unit="step", disable=not show,
               desc="simulate")
    wall_before = at.wall_seconds
    while at.frames_done < n_frames:
        todo = min(frames_per_chunk, n_frames - at.frames_done)
        alive = int(np.sum(np.asarray(state.alive)))
        state, frames = runner.advance(state, todo, budget=at.budget)
        at.state, at.model = state, runner.model
        at.frames.append(frames)
        at.frames_done += todo
        at.particle_steps += alive * todo * steps_per_frame
        at.compile_seconds, at.run_seconds, at.regrowths = runner.compile_seconds, runner.run_seconds, runner.regrowths
        at.wall_seconds = wall_before + _time.perf_counter() - t_start
        bar.update(todo * steps_per_frame)
        rate = particle_steps_per_second(at.particle_steps, at.run_seconds)
        shown = {"pps": "—" if rate is None else f"{rate:.3g}"}
        if sampler is not None and sampler.width <= 3:
            last = _last_values(frames.history, sampler.width)
            shown.update({c.split(" [")[0]: f"{v:.3g}" for c, v in zip(columns(specs), last)})
        bar.set_postfix(shown)
        if on_chunk is not None:
            on_chunk(at)
        if should_stop is not None and at.frames_done < n_frames and should_stop():
            bar.close()
            raise RunStopped(at)
    bar.close()
    model = runner.model
    records = concat_frames(at.frames)
    times = np.arange(n_frames + 1) * steps_per_frame * model.dt
    summary = {
        "dt": model.dt,
        "dt_critical": sim.dt_critical,
        "steps": steps_total,
        "simulated_time": steps_total * model.dt,
        "particles": scene.n_particles,
        "particle_slots": model.n,
        "frames": n_frames + 1,
        "precision": scene.precision,
        "pair_law": law_in_use(model),
        "wall_seconds": wall_before + _time.perf_counter() - t_start,
        "compile_seconds": at.compile_seconds,
        "run_seconds": at.run_seconds,
        "particle_steps": at.particle_steps,
        "particle_steps_per_second": particle_steps_per_second(at.particle_steps, at.run_seconds),
        "list_rebuilds": int(state.lists.rebuilds),
        "buffer_regrowths": at.regrowths,
        "neighbor_capacity": model.neighbor_capacity,
        "wall_capacity": model.wall_capacity,
        "cell_capacity": model.grid.cell_capacity,
        "removed": int(np.sum(np.isfinite(np.asarray(state.removed_time)))),
        "compensated_sums": model.compensated,
        "displacement_limit": model.displacement_limit,
        "limited_disk_steps": int(state.limited) if state.limited is not None else 0,
        "physics": dataclasses.asdict(model.physics) | {
            "walls": model.walls is not None,
            "sinks": bool(model.sinks),
            "bonds": model.bond_pairs is not None,
            "local_damping": model.local_damping,
            "uniform_material": model.uniform_material is not None,
        },
    }
    return RunResult(
        time=times,
        position=records.position,
        velocity=records.velocity,
        angular_velocity=records.angular_velocity,
        alive=records.alive,
        kinetic_energy=records.kinetic_energy,
        radius=np.asarray(state.radius),
        removed_time=np.asarray(state.removed_time),
        state=state,
        simulation=dataclasses.replace(sim, model=model, state=state),
        summary=summary,
        history=(history_table(specs, model.dt, *(records.history[k].reshape(-1, *records.history[k].shape[2:])
                                                  for k in ("step", "values", "sampled"))) if sampler else None),
        contacts=records.contacts,
        bonds=records.bonds,
        servo_offset=None if records.servo is None else np.asarray(records.servo),
    )
