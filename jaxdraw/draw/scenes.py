"""The paper's model of a draw as scenes: the setup of a draw and its build.

Source: "Numerical Simulation of Ore Particle Flow Behaviour through a Single
Drawpoint under the Influence of a Flexible Barrier", section 2 (here "the
paper"). Its Tables 1-4 are in :mod:`jaxdraw.draw.paper`; everything else the model needs is a field of :class:`DrawSetup`, with the
paper's values as defaults (:func:`paper_setup`) and a reduced version of the
same study that finishes in minutes (:func:`quick_setup`, see docs/draw.md).

:func:`build_scene` turns a setup into an engine :class:`~jaxdraw.engine.scene.Scene`
and a :class:`Layout` saying which particle slot is what. The scene holds

- the outline of :mod:`jaxdraw.draw.geometry`, wall k of the paper's Figure 2 in
  row k - 1, the drawpoint to be opened (wall 12) a polyline of its own so
  that once it is gone the edges of the opening act as corners;
- slots 0..nb-1 for the barrier (Table 3), bonded to their neighbours in a
  chain from the start, so that the compiled step contains the bonds; they
  are taken out before stage 1 and brought back in stage 3 (:mod:`jaxdraw.draw`);
- the ore of stage 1, generated at random without overlap at
  ``relax_radius`` times its size, between
  ``generation_bottom`` and ``generation_top`` (8 and 130 cm);
- spare slots for the waste of the synchronous filling (Table 4), which reuses
  the slots of the drawn and trimmed disks;
- a sink just below the drawpoint, which takes out the disks leaving through it.

One material table serves all stages, [ore_deposit (Table 1), ore (Table 2),
barrier (Table 3), waste (Table 4), wall (Table 1)], and every id is passed to
:func:`jaxdraw.engine.simulate.build` as ``materials_for_fill``, so that moving from
one stage to the next only changes the state and the parameters and nothing
recompiles.

Lengths in m, masses in kg (per thickness t), times in s.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from typing import Optional

import numpy as np

from jaxdraw.draw import geometry
from jaxdraw.engine.bonds import bond_stiffness_from_modulus
from jaxdraw.draw.geometry import ModelOutline, WallSegment
from jaxdraw.draw.paper import (BARRIER_RADIUS_TEXT, TABLE_1_PARTICLES, TABLE_1_WALL, TABLE_2, TABLE_3,
                                TABLE_4, BarrierTable, ParticleTable)
from jaxdraw.engine.materials import Material
from jaxdraw.engine.neighbors import split_radius
from jaxdraw.engine.packing import random_disks
from jaxdraw.engine.particles import disk_mass
from jaxdraw.engine.scene import BondSpec, Scene, walls_from_polylines

__all__ = [
    "MATERIALS",
    "DrawSetup",
    "paper_setup",
    "quick_setup",
    "SETUPS",
    "MATERIAL_PARAMETERS",
    "PARAMETER_ALIASES",
    "unknown_parameter",
    "setup",
    "Layout",
    "build_scene",
    "interior_area",
]



# Material ids of the one table every stage uses.
MATERIALS = ("ore_deposit", "ore", "barrier", "waste", "wall")
ORE_DEPOSIT, ORE, BARRIER, WASTE, WALL = range(len(MATERIALS))

# The numbers of the material tables a setup can change by name,
# "MATERIAL.ATTRIBUTE" -> (id of MATERIALS, attribute of its table): Tables
# 1-4's stiffnesses [N/m], friction, rolling resistance [-] and densities
# [kg/m^3]. The tables' radius and the barrier's bond modulus are not among
# them: the setup's ore_radius, barrier_radius and bond_modulus are what the
# scene uses.
_TABLE_NUMBERS = {
    ParticleTable: ("normal_stiffness", "shear_stiffness", "friction", "density", "rolling_resistance"),
    BarrierTable: ("normal_stiffness", "shear_stiffness", "friction", "density"),
    type(TABLE_1_WALL): ("normal_stiffness", "shear_stiffness", "friction"),
}
MATERIAL_PARAMETERS = {f"{name}.{attr}": (k, attr)
                       for k, (name, table) in enumerate(zip(MATERIALS, (TABLE_1_PARTICLES, TABLE_2, TABLE_3,
                                                                         TABLE_4, TABLE_1_WALL)))
                       for attr in _TABLE_NUMBERS[type(table)]}
# Short names for the draw's ore (Table 2): what a calibration of the draw fits.
PARAMETER_ALIASES = {"friction": "ore.friction", "rolling_resistance": "ore.rolling_resistance"}


# --------------------------------------------------------------------------
# The setup of a draw


@dataclasses.dataclass(frozen=True)
class DrawSetup:
    """Everything that defines a draw; the defaults are the paper's (section 2).

    Model:
      outline: the walls (:class:`~jaxdraw.draw.geometry.ModelOutline`); its
        ``ore_height`` is the height of the trim (stage 2, 1.28 m).
      generation_bottom, generation_top: the band of stage 1 (0.08, 1.30 m).
      generation_fraction: solid area generated over the model's interior
        area below generation_top [-]; enough that the deposit, once settled,
        stands above ore_height everywhere.
      ore_radius, barrier_radius [m]: Tables 1, 2, 4 (0.008) and the text of
        stage 3 (0.015; Table 3 prints 0.0015).
      barrier_gap: gap between neighbouring barrier disks, as a fraction of
        their diameter [-].
      tables: (Table 1 particles, Table 2, Table 3, Table 4, Table 1 wall).
      stiffness_scale: factor on every contact stiffness of Tables 1-4 [-]
        (1 for the paper; the bonds keep bond_modulus).
      bond_modulus [Pa], bond_tensile_strength, bond_shear_strength [Pa]:
        the barrier's parallel bonds (Table 3; the paper gives no strengths
        and chose the modulus so that the barrier does not rupture: inf).
      thickness [m]: disk thickness t; masses are per t.
    Process:
      local_damping: PFC's alpha in stages 1-4 (PFC's default 0.7).
      draw_damping: alpha during the draw.
      relax_radius, relax_steps, relax_stiffness: stage 1's generation
        (PFC's radius expansion): centres are placed at random without
        overlap for disks of relax_radius times their radius, which then
        grow to full size in relax_steps geometric steps of one chunk each,
        without gravity, with contacts relax_stiffness times as stiff as
        Table 1's; then the stiffness is raised tenfold per chunk to Table 1's.
      settle_ratio: a stage has settled when the mean kinetic energy per disk
        is below settle_ratio * m g d (m, d: mean mass and diameter of the ore
        disks) [-]; settle_time_max [s] bounds each settling.
      layer_spacing [m]: height of the marked layers (stage 4).
      fill_mass [kg]: waste of the same mass is generated after each
        fill_mass drawn (synchronous filling).
      draw_interval [s]: simulated time of one draw.
      chunk_time [s]: host check interval within a draw (drawn particles
        recorded, fill generated); divides draw_interval.
      min_draw_mass [kg]: the draw ends after a draw in which less than this
        flowed out by itself, not counting what hang-up clearing pulled out
        (the paper's last two draws yielded 22 and 2 kg).
      max_draws: the draw ends after this many draws at the latest.
      hangup_time [s], hangup_disks: when no disk has left through the
        drawpoint for hangup_time, the hangup_disks lowest disks in the
        drawpoint's funnel (between its two slopes, below ridge height) are
        pulled out and count as drawn, as a loader clears a hang-up; this
        repeats every hangup_time (at the first chunk boundary after it)
        until the flow resumes. 0 turns it off. With
        Table 2's rolling resistance our 2D disks arch across the funnel
        within the first draw (docs/draw.md); the paper's draw ran 28 draws.
      snapshots_per_draw: positions kept per draw for Figure 4 and the
        animation.
      sink_depth [m]: depth of the sink below the drawpoint.
      dt_safety: factor on the critical time step [-].
      skin [m]: the neighbour lists' skin (:attr:`jaxdraw.engine.scene.Scene.skin`):
        pairs closer than R_i + R_j + skin are listed, and the lists are
        rebuilt once a disk has moved half of it. None: the engine's default,
        0.5 times the mean radius of the scene's disks. The cells' capacity
        follows it (a larger skin makes larger cells).
      precision: 'float32' or 'float64'. seed: random generation.
    """

    name: str = "paper"
    outline: ModelOutline = ModelOutline()
    generation_bottom: float = 0.08
    generation_top: float = 1.30
    generation_fraction: float = 0.86
    ore_radius: float = TABLE_2.radius
    barrier_radius: float = BARRIER_RADIUS_TEXT
    barrier_gap: float = 0.01
    tables: tuple = (TABLE_1_PARTICLES, TABLE_2, TABLE_3, TABLE_4, TABLE_1_WALL)
    stiffness_scale: float = 1.0
    bond_modulus: float = TABLE_3.bond_modulus
    bond_tensile_strength: float = math.inf
    bond_shear_strength: float = math.inf
    thickness: float = 1.0
    local_damping: float = 0.7
    draw_damping: float = 0.7
    relax_radius: float = 0.5
    relax_steps: int = 10
    relax_stiffness: float = 1e-2
    settle_ratio: float = 1e-4
    settle_time_max: float = 3.0
    layer_spacing: float = 0.08
    fill_mass: float = 10.0
    draw_interval: float = 5.0
    chunk_time: float = 0.05
    min_draw_mass: float = 5.0
    max_draws: int = 60
    hangup_time: float = 0.1
    hangup_disks: int = 3
    snapshots_per_draw: int = 2
    sink_depth: float = 0.04
    dt_safety: float = 0.8
    skin: Optional[float] = None
    precision: str = "float32"
    seed: int = 0

    def __post_init__(self):
        o = self.outline
        positive = ("generation_fraction", "ore_radius", "barrier_radius", "stiffness_scale",
                    "bond_modulus", "thickness", "relax_radius", "relax_stiffness", "settle_ratio",
                    "settle_time_max", "layer_spacing", "fill_mass", "draw_interval", "chunk_time",
                    "sink_depth", "dt_safety")
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"DrawSetup.{name} must be a positive number, got {v!r}")
        if not (self.relax_radius <= 1 and self.relax_stiffness <= 1):
            raise ValueError("DrawSetup.relax_radius and relax_stiffness must not exceed 1")
        if not (isinstance(self.relax_steps, int) and self.relax_steps >= 1):
            raise ValueError(f"DrawSetup.relax_steps must be a positive integer, got {self.relax_steps!r}")
        for name in ("local_damping", "draw_damping"):
            if not 0 <= getattr(self, name) < 1:
                raise ValueError(f"DrawSetup.{name} must lie in [0, 1), got {getattr(self, name)!r}")
        if not 0 <= self.barrier_gap < 1:
            raise ValueError(f"DrawSetup.barrier_gap must lie in [0, 1), got {self.barrier_gap!r}")
        if not o.ridge_height <= self.generation_bottom < self.generation_top:
            raise ValueError("DrawSetup: need ridge_height <= generation_bottom < generation_top, got "
                             f"{o.ridge_height}, {self.generation_bottom}, {self.generation_top}")
        if self.generation_top < o.ore_height:
            raise ValueError(f"DrawSetup.generation_top ({self.generation_top}) must reach the "
                             f"trim height outline.ore_height ({o.ore_height})")
        if self.generation_top + 4 * self.barrier_radius > o.wall_height:
            raise ValueError(f"DrawSetup: the side walls (outline.wall_height = {o.wall_height}) "
                             "must stand at least two barrier diameters above generation_top "
                             f"({self.generation_top})")
        steps = self.draw_interval / self.chunk_time
        if abs(steps - round(steps)) > 1e-6 or round(steps) < 1:
            raise ValueError(f"DrawSetup.chunk_time ({self.chunk_time}) must divide draw_interval "
                             f"({self.draw_interval})")
        if self.hangup_time < 0 or not (isinstance(self.hangup_disks, int) and self.hangup_disks >= 1):
            raise ValueError("DrawSetup.hangup_time must be >= 0 and hangup_disks a positive integer, got "
                             f"{self.hangup_time!r}, {self.hangup_disks!r}")
        if self.min_draw_mass < 0:
            raise ValueError(f"DrawSetup.min_draw_mass must be >= 0, got {self.min_draw_mass!r}")
        if not (isinstance(self.max_draws, int) and self.max_draws >= 1):
            raise ValueError(f"DrawSetup.max_draws must be a positive integer, got {self.max_draws!r}")
        if not (isinstance(self.snapshots_per_draw, int) and 1 <= self.snapshots_per_draw <= steps):
            raise ValueError("DrawSetup.snapshots_per_draw must be an integer between 1 and "
                             f"draw_interval / chunk_time ({round(steps)}), got {self.snapshots_per_draw!r}")
        if self.skin is not None and not (isinstance(self.skin, (int, float)) and not isinstance(self.skin, bool)
                                          and math.isfinite(self.skin) and self.skin > 0):
            raise ValueError(f"DrawSetup.skin must be None or a positive number [m], got {self.skin!r}")
        if self.precision not in ("float32", "float64"):
            raise ValueError(f"DrawSetup.precision must be 'float32' or 'float64', got {self.precision!r}")
        if len(self.tables) != len(MATERIALS):
            raise ValueError(f"DrawSetup.tables must hold {len(MATERIALS)} tables ({', '.join(MATERIALS)})")
        if o.n_drawpoints % 2 == 0:
            raise ValueError("DrawSetup.outline needs an odd number of drawpoints (the centre one is opened)")

    def replace(self, **changes) -> "DrawSetup":
        """A copy with ``changes``: fields of the setup, and material numbers by name.

        A material number is ``MATERIAL.ATTRIBUTE`` of :data:`MATERIAL_PARAMETERS`
        (``ore.rolling_resistance``, ``barrier.friction``, ``wall.normal_stiffness``)
        or an alias of :data:`PARAMETER_ALIASES` (``rolling_resistance`` and
        ``friction`` are the ore's, Table 2); it replaces that number of the
        setup's ``tables``. Pass dotted names as ``replace(**{"ore.friction": 0.4})``.
        An unknown name raises ValueError with the nearest known names.
        """
        fields = {f.name for f in dataclasses.fields(self)}
        plain = {k: v for k, v in changes.items() if k in fields and k not in PARAMETER_ALIASES}
        named = {k: v for k, v in changes.items() if k not in plain}
        if not named:
            return dataclasses.replace(self, **plain)
        tables = list(plain.get("tables", self.tables))
        seen = {}
        for name, value in named.items():
            full = PARAMETER_ALIASES.get(name, name)
            if full not in MATERIAL_PARAMETERS:
                raise ValueError(f"unknown parameter {unknown_parameter(name)}")
            if full in seen:
                raise ValueError(f"DrawSetup: {seen[full]!r} and {name!r} are the same number ({full}); give one")
            seen[full] = name
            k, attr = MATERIAL_PARAMETERS[full]
            least = 0.0 if attr in ("friction", "rolling_resistance") else None
            if (isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value)
                    or (value < least if least is not None else value <= 0)):
                bound = "a number >= 0" if least is not None else "a positive number"
                raise ValueError(f"DrawSetup: {name} must be {bound}, got {value!r}")
            tables[k] = dataclasses.replace(tables[k], **{attr: float(value)})
        return dataclasses.replace(self, **plain, tables=tuple(tables))

    def value(self, name: str) -> float:
        """The number called ``name``: a field of the setup or a material number (see :meth:`replace`)."""
        full = PARAMETER_ALIASES.get(name, name)
        if full in MATERIAL_PARAMETERS:
            k, attr = MATERIAL_PARAMETERS[full]
            return getattr(self.tables[k], attr)
        if name in {f.name for f in dataclasses.fields(self)}:
            return getattr(self, name)
        raise ValueError(f"unknown parameter {unknown_parameter(name)}")

    @property
    def chunks_per_draw(self) -> int:
        return int(round(self.draw_interval / self.chunk_time))

    @property
    def ore_table(self) -> ParticleTable:
        return self.tables[ORE]

    @property
    def barrier_table(self) -> BarrierTable:
        return self.tables[BARRIER]

    def materials(self) -> tuple[Material, ...]:
        """The one material table of every stage, ids as :data:`MATERIALS`."""
        s = self.stiffness_scale
        return tuple(t.material(name, s) for name, t in zip(MATERIALS, self.tables))

    def ore_disk_mass(self) -> float:
        """Mass of one ore disk [kg]: rho pi r^2 t (Table 2), :func:`~jaxdraw.engine.particles.disk_mass`."""
        return float(disk_mass(self.ore_radius, self.ore_table.density, self.thickness))

    def barrier_count(self) -> int:
        """Barrier disks across the model: as many as fit with barrier_gap between them."""
        pitch = 2 * self.barrier_radius * (1 + self.barrier_gap)
        return int(math.floor((self.outline.width - 2 * self.barrier_radius) / pitch + 1e-9)) + 1


def paper_setup(**changes) -> DrawSetup:
    """The paper's draw (section 2), with any field changed by ``changes``.

    The paper does not give the draw's interval, the fill's quantum or its
    stopping mass. The defaults: a draw of 5 s yields about the paper's
    80-110 kg (Table 6) at the ~18 kg/s this model draws; waste follows every
    10 kg; a draw in which less than 5 kg flows out by itself (hang-up
    clearing not counted) ends the study, as the paper's last one (2 kg)
    would and the one before it (22 kg) would not.
    """
    return DrawSetup(**changes)


QUICK_HEIGHT = 0.40  # m of ore in the quick scene


def quick_setup(**changes) -> DrawSetup:
    """A reduced version of the paper's study that runs in about a minute on two cores.

    What it changes (docs/draw.md gives the reasoning): the model is 0.64 m
    wide with three drawpoints 0.24 m apart and holds 0.40 m of ore, instead
    of 1.68 m, seven drawpoints and 1.28 m. Contact stiffnesses are a tenth of
    Tables 1-4 (overlaps stay below 1 % of a radius), which lengthens the
    time step threefold. The bond modulus is scaled by (0.40 / 1.28)^3, so
    that the barrier's bending stiffness against the load over a void as wide
    as the draw column (which scales with the model's height) is the paper's:
    a beam's sag over its span goes as q l^3 / (E I). Draws are 0.5 s, the
    fill quantum 2 kg. The disks, the drawpoint, the materials' friction,
    rolling resistance and densities, the barrier's radius and the six
    stages are the paper's.
    """
    outline = ModelOutline(width=0.64, n_drawpoints=3, drawpoint_spacing=0.24,
                           drawpoint_half_width=0.04, ridge_height=0.08,
                           wall_height=0.56, ore_height=QUICK_HEIGHT)
    scale = QUICK_HEIGHT / ModelOutline().ore_height
    base = dict(name="quick", outline=outline, generation_top=QUICK_HEIGHT + 0.02, stiffness_scale=0.1,
                bond_modulus=TABLE_3.bond_modulus * scale**3, layer_spacing=0.04, fill_mass=2.0,
                draw_interval=0.5, chunk_time=0.05, min_draw_mass=1.0, max_draws=40, snapshots_per_draw=1,
                settle_time_max=1.5)
    base.update(changes)
    return DrawSetup(**base)


SETUPS = {"paper": paper_setup, "quick": quick_setup}


def unknown_parameter(name: str) -> str:
    """Why ``name`` is not a number of a setup, with the nearest names that are."""
    known = sorted({f.name for f in dataclasses.fields(DrawSetup)} | set(MATERIAL_PARAMETERS) | set(PARAMETER_ALIASES))
    near = difflib.get_close_matches(name, known, n=3, cutoff=0.6)
    hint = f"; did you mean {' or '.join(repr(n) for n in near)}?" if near else ""
    return (f"{name!r}: not a field of DrawSetup nor a material number (MATERIAL.ATTRIBUTE, MATERIAL one "
            f"of {', '.join(MATERIALS)}){hint}")


def setup(name: str, **changes) -> DrawSetup:
    """The named setup ('paper' or 'quick') with ``changes`` (fields, and material numbers as :meth:`DrawSetup.replace`)."""
    if name not in SETUPS:
        raise ValueError(f"unknown scene {name!r}; choose one of {', '.join(SETUPS)}")
    fields = {f.name for f in dataclasses.fields(DrawSetup)}
    plain = {k: v for k, v in changes.items() if k in fields and k not in PARAMETER_ALIASES}
    named = {k: v for k, v in changes.items() if k not in plain}
    base = SETUPS[name](**plain)
    return base.replace(**named) if named else base


# --------------------------------------------------------------------------
# The engine scene


@dataclasses.dataclass(frozen=True)
class Layout:
    """What each part of a built scene is.

    scene: the engine's Scene. walls: the outline's walls (row k of the
    scene's walls is wall number k + 1). drawpoint: the number of the wall
    opened (the centre one, 12 in the paper); drawpoint_x: its centre [m].
    sink: the sink's rectangle. barrier_slots: [nb] slots of the barrier, in
    chain order (bond k joins barrier_slots[k] and barrier_slots[k + 1]).
    ore_slots: [n0] slots of the generated ore. capacity: particle slots.
    """

    setup: DrawSetup
    scene: Scene
    walls: tuple[WallSegment, ...]
    drawpoint: int
    drawpoint_x: float
    sink: tuple[float, float, float, float]
    barrier_slots: np.ndarray
    ore_slots: np.ndarray
    capacity: int


def interior_area(outline: ModelOutline, top: float, samples: int = 20001) -> float:
    """Area of the model's interior below height ``top`` [m^2]: the rectangle
    width x top less the solid ridges and end slopes below ridge height."""
    x = np.linspace(0.0, outline.width, samples)
    floor = geometry.floor_height(outline, x)
    return float(outline.width * top - np.trapezoid(floor, x))


def _wall_rows(outline: ModelOutline, opened: int):
    """Scene wall rows, one per wall in number order; wall ``opened`` is a
    polyline of its own so that its neighbours' end points act once it is gone."""
    segments = geometry.walls(outline)
    chains, current = [], []
    for w in segments:
        if w.number == opened:
            chains += [current, [w]]
            current = []
        else:
            current.append(w)
    chains.append(current)
    polylines = []
    for chain in chains:
        if chain:
            pts = [chain[0].start] + [w.end for w in chain]
            polylines.append({"points": pts, "material": WALL})
    return tuple(segments), walls_from_polylines(polylines)


def _cell_capacity(r: float, r_cells: float, skin: Optional[float] = None) -> int:
    """Disks of radius r whose centres fit in a cell of side 2 r_cells + skin
    (the engine's cell: r_cells its largest radius, or where the barrier's
    few larger disks are searched apart, the ore's; skin None: the engine's
    default, about r/2), with room to spare, so that a dense packing never
    overflows a cell (each overflow recompiles): the fewer of (side / 2r +
    1)^2 + 2 and one more than the pigeonhole bound for centres 1.8 r apart
    (10 % overlap), ceil(side sqrt 2 / 1.8 r)^2 + 1."""
    side = 2 * r_cells + (0.5 * r if skin is None else skin)
    by_area = int(math.ceil((side / (2 * r) + 1) ** 2)) + 2
    by_pigeonhole = int(math.ceil(side * math.sqrt(2) / (1.8 * r))) ** 2 + 1
    return min(by_area, by_pigeonhole)


def build_scene(s: DrawSetup) -> Layout:
    """The scene of stage 1 (see the module docstring), deterministic in ``s.seed``."""
    o = s.outline
    opened = geometry.centre_drawpoint(o)
    walls, rows = _wall_rows(o, opened)
    rng = np.random.default_rng(s.seed)

    r = s.ore_radius
    count = int(round(s.generation_fraction * interior_area(o, s.generation_top) / (math.pi * r * r)))
    # Centres at least 2 r * relax_radius apart (no overlap at the starting
    # radius of stage 1's expansion) and at least r from the side walls.
    r0 = r * s.relax_radius
    margin = r - r0
    ore_pos, _ = random_disks(rng, count, r0, r0,
                              (margin, s.generation_bottom + margin, o.width - margin, s.generation_top - margin))
    ore_rad = np.full(count, r)

    nb = s.barrier_count()
    rb = s.barrier_radius
    # Placeholders near the top of the side walls; the slots are emptied
    # before stage 1 and the barrier is laid on the ore in stage 3.
    bx = np.linspace(rb, o.width - rb, nb)
    barrier_pos = np.stack([bx, np.full(nb, o.wall_height - rb)], axis=1)

    position = np.concatenate([barrier_pos, ore_pos])
    radius = np.concatenate([np.full(nb, rb), ore_rad])
    material = np.concatenate([np.full(nb, BARRIER), np.full(count, ORE_DEPOSIT)]).astype(np.int32)
    n0 = nb + count
    capacity = n0 + max(16, int(0.02 * count))

    i = np.arange(nb - 1)
    kn_bar, ks_bar = (np.asarray(v, float) for v in bond_stiffness_from_modulus(
        s.bond_modulus, s.barrier_table.stiffness_ratio, np.full(nb - 1, rb), np.full(nb - 1, rb)))
    bonds = BondSpec(i=i, j=i + 1, normal_stiffness=kn_bar, shear_stiffness=ks_bar,
                     radius_multiplier=np.ones(nb - 1), tensile_strength=np.full(nb - 1, s.bond_tensile_strength),
                     shear_strength=np.full(nb - 1, s.bond_shear_strength))

    dp = geometry.wall(o, opened)
    cx = dp.midpoint[0]
    sink = (dp.start[0] - r, -s.sink_depth, dp.end[0] + r, dp.start[1])
    pad = max(0.05, 4 * rb)
    domain = (-pad, -s.sink_depth - pad, o.width + pad, o.wall_height + pad)
    scene = Scene(
        materials=s.materials(),
        position=position,
        radius=radius,
        material=material,
        velocity=np.zeros((n0, 2)),
        angular_velocity=np.zeros(n0),
        fixed=np.zeros(n0, bool),
        **rows,
        sinks=(sink,),
        bonds=bonds,
        dt="auto",
        dt_safety=s.dt_safety,
        gravity=(0.0, -9.81),
        local_damping=s.local_damping,
        thickness=s.thickness,
        precision=s.precision,
        seed=s.seed,
        domain=domain,
        capacity=capacity,
        output_interval=s.chunk_time,
        skin=s.skin,
        cell_capacity=_cell_capacity(r, split_radius(radius) or max(r, rb), s.skin),
        # The scene holds the barrier disks where they will go (their slots are
        # emptied before the first step and refilled at stage 3), so its
        # initial overlaps are not the run's; the stages grow disks from half
        # size and never start deep overlaps: no displacement cap.
        max_displacement=0,
    )
    return Layout(setup=s, scene=scene, walls=walls, drawpoint=opened, drawpoint_x=float(cx), sink=sink,
                  barrier_slots=np.arange(nb), ore_slots=np.arange(nb, n0), capacity=capacity)
