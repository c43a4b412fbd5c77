"""Figures of a draw, set to be read beside the paper's Figures 3-11.

Every function takes host arrays or the results of :mod:`jaxdraw.draw.analysis`,
builds a new matplotlib figure on an Agg canvas (no pyplot, no global state,
safe without a display) and returns it; saving is the caller's business
(``fig.savefig(path)``; for :func:`animate_draw`,
``anim.save(path, writer=matplotlib.animation.PillowWriter(fps=...))``).

Lengths are plotted in metres, masses in kilograms. Disks are drawn at their
true size in data units.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from matplotlib import animation, colors
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.figure import Figure

from jaxdraw.draw import analysis
from jaxdraw.draw.geometry import WallSegment

__all__ = [
    "LAYER_COLORS",
    "BARRIER_COLOR",
    "FILL_COLOR",
    "Snapshot",
    "plot_marked_layers",
    "plot_draw_column",
    "plot_column_boundaries",
    "plot_column_height",
    "plot_barrier_profiles",
    "plot_cavity",
    "animate_draw",
]

# Marked layers alternate between two colours, as PFC's grouped layers do in
# the paper's Figure 3; barrier and fill get their own.
LAYER_COLORS = ("#d9b26f", "#3f6fa8")
BARRIER_COLOR = "#c0392b"
FILL_COLOR = "#9a9a9a"
WALL_COLOR = "black"


@dataclasses.dataclass(frozen=True)
class Snapshot:
    """The particles at one moment, for :func:`plot_marked_layers` and :func:`animate_draw`.

    positions: [n, 2] centres [m]; radii: [n] [m]; layer: [n] int marked
    layer of each ore particle (analysis.layer_index of its initial height;
    ignored for barrier and fill); is_barrier, is_fill: [n] bool (default all
    False); label: a title, e.g. "draw 5, 398 kg".
    """

    positions: np.ndarray
    radii: np.ndarray
    layer: np.ndarray
    is_barrier: np.ndarray | None = None
    is_fill: np.ndarray | None = None
    label: str = ""

    def __post_init__(self):
        p = np.asarray(self.positions, dtype=float)
        if p.ndim != 2 or p.shape[1] != 2:
            raise ValueError(f"Snapshot.positions must have shape [n, 2], got {p.shape}")
        n = p.shape[0]
        r = np.asarray(self.radii, dtype=float)
        layer = np.asarray(self.layer)
        if r.shape != (n,):
            raise ValueError(f"Snapshot.radii must have shape [{n}], got {r.shape}")
        if layer.shape != (n,) or (n and layer.dtype.kind not in "iu"):
            raise ValueError(f"Snapshot.layer must be [{n}] integers, got {layer.shape} "
                             f"{layer.dtype}")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(r))):
            raise ValueError("Snapshot positions and radii must be finite")
        masks = {}
        for name in ("is_barrier", "is_fill"):
            m = getattr(self, name)
            m = np.zeros(n, dtype=bool) if m is None else np.asarray(m, dtype=bool)
            if m.shape != (n,):
                raise ValueError(f"Snapshot.{name} must have shape [{n}], got {m.shape}")
            masks[name] = m
        object.__setattr__(self, "positions", p)
        object.__setattr__(self, "radii", r)
        object.__setattr__(self, "layer", layer.astype(int))
        for name, m in masks.items():
            object.__setattr__(self, name, m)

    def colors(self, layer_colors=LAYER_COLORS, barrier_color=BARRIER_COLOR,
               fill_color=FILL_COLOR) -> np.ndarray:
        """[n, 4] RGBA per particle."""
        palette = colors.to_rgba_array(layer_colors)
        rgba = palette[np.mod(self.layer, len(palette))]
        rgba[self.is_fill] = colors.to_rgba(fill_color)
        rgba[self.is_barrier] = colors.to_rgba(barrier_color)
        return rgba


# --------------------------------------------------------------------------
# Helpers


def _figure(n_panels: int = 1, ncols: int | None = None, panel_size=(4.0, 3.5),
            share: bool = True):
    ncols = min(n_panels, 4) if ncols is None else ncols
    nrows = -(-n_panels // ncols)
    fig = Figure(figsize=(panel_size[0] * ncols, panel_size[1] * nrows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False, sharex=share, sharey=share).ravel()
    for ax in axes[n_panels:]:
        fig.delaxes(ax)
    return fig, list(axes[:n_panels])


def _disks(ax, positions, radii, facecolors, **kw) -> EllipseCollection:
    d = 2.0 * np.asarray(radii, dtype=float)
    coll = EllipseCollection(d, d, np.zeros_like(d), units="xy", offsets=positions,
                             offset_transform=ax.transData, facecolors=facecolors,
                             linewidths=0, **kw)
    ax.add_collection(coll)
    return coll


def _walls(ax, walls: Sequence[WallSegment] | None, opened: Sequence[int] = ()):
    if not walls:
        return None
    segs = [[w.start, w.end] for w in walls]
    styles = ["dotted" if w.number in opened else "solid" for w in walls]
    coll = LineCollection(segs, colors=WALL_COLOR, linewidths=1.2, linestyles=styles)
    ax.add_collection(coll)
    return coll


def _limits(ax, positions, radii, walls=None, pad=0.02):
    p = np.asarray(positions, dtype=float).reshape(-1, 2)
    r = np.asarray(radii, dtype=float).reshape(-1)
    xs = [p[:, 0] - r, p[:, 0] + r] if p.size else []
    ys = [p[:, 1] - r, p[:, 1] + r] if p.size else []
    if walls:
        pts = np.array([pt for w in walls for pt in (w.start, w.end)])
        xs.append(pts[:, 0])
        ys.append(pts[:, 1])
    if not xs:
        return
    x, y = np.concatenate(xs), np.concatenate(ys)
    ax.set_xlim(x.min() - pad, x.max() + pad)
    ax.set_ylim(y.min() - pad, y.max() + pad)


def _labels(labels, n, default):
    if labels is None:
        return [default.format(i + 1) for i in range(n)]
    labels = list(labels)
    if len(labels) != n:
        raise ValueError(f"expected {n} labels, got {len(labels)}")
    return labels


def _as_list(obj, kind):
    items = [obj] if isinstance(obj, kind) else list(obj)
    if not items:
        raise ValueError(f"need at least one {kind.__name__}")
    for it in items:
        if not isinstance(it, kind):
            raise ValueError(f"expected {kind.__name__}, got {type(it).__name__}")
    return items


def _xy_label(ax):
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


# --------------------------------------------------------------------------
# Figures


def plot_marked_layers(snapshots: Snapshot | Sequence[Snapshot], *,
                       walls: Sequence[WallSegment] | None = None, opened: Sequence[int] = (),
                       ncols: int | None = None) -> Figure:
    """Particles coloured by marked layer, barrier and fill in their own colours.

    Figures 3 (before the draw) and 4 (during it): one panel per snapshot.
    walls: the outline (geometry.walls); opened: wall numbers drawn dotted
    (the opened drawpoint).
    """
    snaps = _as_list(snapshots, Snapshot)
    fig, axes = _figure(len(snaps), ncols, panel_size=(4.5, 4.0))
    for ax, s in zip(axes, snaps):
        _disks(ax, s.positions, s.radii, s.colors())
        _walls(ax, walls, opened)
        _limits(ax, s.positions, s.radii, walls)
        ax.set_aspect("equal")
        ax.set_title(s.label)
        _xy_label(ax)
    _key(fig, [("ore, by marked layer", LAYER_COLORS[0], "disk"), ("", LAYER_COLORS[1], "disk"),
               ("barrier", BARRIER_COLOR, "disk"), ("waste (fill)", FILL_COLOR, "disk")]
         + ([("drawpoint, opened", "k", "dotted")] if opened else []))
    return fig


def _key(fig, entries):
    """One legend for the whole figure, below its panels. entries: (label,
    colour, kind) with kind "disk", "line" or "dotted"; an entry with an empty
    label joins its symbol to the entry before it."""
    from matplotlib.legend_handler import HandlerTuple
    from matplotlib.lines import Line2D

    handles, labels = [], []
    for label, color, kind in entries:
        if kind == "disk":
            handle = Line2D([], [], marker="o", linestyle="", markersize=8, markerfacecolor=color,
                            markeredgecolor="none")
        else:
            handle = Line2D([], [], color=color, linestyle=":" if kind == "dotted" else "-")
        if label or not handles:
            handles.append([handle])
            labels.append(label)
        else:
            handles[-1].append(handle)
    # As many columns as the figure's width holds (about 2.2 inches an entry), so that a
    # one-panel figure's key wraps onto two rows instead of running off its sides.
    ncols = max(1, min(len(labels), int(fig.get_figwidth() // 2.2)))
    fig.legend([tuple(h) for h in handles], labels, loc="outside lower center", ncols=ncols,
               fontsize="small", frameon=False, handler_map={tuple: HandlerTuple(ndivide=None)})


def plot_draw_column(initial_positions, radii, drawn: Sequence, *,
                     boundaries: Sequence[analysis.ColumnBoundary] | None = None,
                     labels: Sequence[str] | None = None,
                     walls: Sequence[WallSegment] | None = None,
                     ncols: int | None = None) -> Figure:
    """The draw column after several draws (Figure 5), one panel per draw.

    initial_positions: [N, 2] initial centres of all particles [m]; radii:
    [N] [m]; drawn: per draw, the indices (int array) or mask ([N] bool) of
    the particles drawn up to that draw. Undrawn particles are drawn faint,
    drawn ones solid; boundaries (analysis.column_boundary, one per draw)
    are overlaid as lines.
    """
    p = np.asarray(initial_positions, dtype=float)
    r = np.asarray(radii, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or r.shape != (p.shape[0],):
        raise ValueError("initial_positions [N, 2] and radii [N] expected, "
                         f"got {p.shape}, {r.shape}")
    drawn = list(drawn)
    if not drawn:
        raise ValueError("drawn: need at least one draw")
    if boundaries is not None and len(boundaries) != len(drawn):
        raise ValueError(f"expected {len(drawn)} boundaries, got {len(boundaries)}")
    labels = _labels(labels, len(drawn), "draw {}")
    fig, axes = _figure(len(drawn), ncols, panel_size=(4.5, 4.0))
    for k, (ax, sel) in enumerate(zip(axes, drawn)):
        sel = np.asarray(sel)
        mask = sel if sel.dtype == bool else np.isin(np.arange(p.shape[0]), sel)
        if mask.shape != (p.shape[0],):
            raise ValueError(f"drawn[{k}] must index the {p.shape[0]} particles")
        _disks(ax, p[~mask], r[~mask], colors.to_rgba("#cfcfcf"))
        _disks(ax, p[mask], r[mask], colors.to_rgba(LAYER_COLORS[1]))
        if boundaries is not None:
            _boundary_lines(ax, boundaries[k], color=BARRIER_COLOR)
        _walls(ax, walls)
        _limits(ax, p, r, walls)
        ax.set_aspect("equal")
        ax.set_title(f"{labels[k]}: {int(mask.sum())} disks drawn")
        _xy_label(ax)
    _key(fig, [("drawn (at their initial positions)", LAYER_COLORS[1], "disk"), ("not drawn", "#cfcfcf", "disk")]
         + ([("column boundary", BARRIER_COLOR, "line")] if boundaries is not None else []))
    return fig


def _boundary_lines(ax, b: analysis.ColumnBoundary, **kw):
    y = b.centres
    ok = b.count > 0
    # Up the right side, back down the left, closed at the top.
    xs = np.concatenate([b.x_left[ok][::-1], b.x_right[ok], b.x_left[ok][-1:]]) + b.axis_x
    ys = np.concatenate([y[ok][::-1], y[ok], y[ok][-1:]])
    (line,) = ax.plot(xs, ys, **kw)
    return line


def plot_column_boundaries(boundaries: Sequence[analysis.ColumnBoundary], *,
                           labels: Sequence[str] | None = None,
                           walls: Sequence[WallSegment] | None = None) -> Figure:
    """The draw column's boundary after several draws on one set of axes (Figure 6).

    Each boundary (analysis.column_boundary) is one closed-at-the-bottom
    curve through its left and right extents.
    """
    bs = _as_list(boundaries, analysis.ColumnBoundary)
    labels = _labels(labels, len(bs), "draw {}")
    fig, (ax,) = _figure(1, panel_size=(5.0, 5.0))
    cmap = colors.LinearSegmentedColormap.from_list("draws", ["#9ecae1", "#08306b"])
    for k, (b, lab) in enumerate(zip(bs, labels)):
        _boundary_lines(ax, b, color=cmap(k / max(len(bs) - 1, 1)), label=lab)
    _walls(ax, walls)
    if walls:
        _limits(ax, np.zeros((0, 2)), np.zeros(0), walls)
    ax.set_aspect("equal")
    ax.legend(fontsize="small")
    _xy_label(ax)
    return fig


def plot_column_height(mass, height, *, reference: tuple | None = None,
                       reference_label: str = "reference", fit=None, fit_label: str = "eq. (4)",
                       demarcation: float | None = None) -> Figure:
    """Draw-column height against accumulated mass drawn (Figures 8 and 9).

    mass: [k] accumulated mass drawn [kg]; height: [k] [m].
    reference: (mass [kg], height [m]) to set beside it, e.g. the paper's
    Table 6 (``jaxdraw.draw.paper.TABLE_6``, heights converted to m), labelled
    ``reference_label``. fit: a
    callable height(mass), e.g. a fitted eq. (4), drawn as a curve labelled
    ``fit_label``. demarcation: a mass [kg] marked by a vertical line (the paper's
    1403 kg, where the column reaches the top).
    """
    m, h = np.asarray(mass, dtype=float), np.asarray(height, dtype=float)
    if m.ndim != 1 or m.shape != h.shape or m.size == 0:
        raise ValueError(f"mass and height must be non-empty 1-D of equal length, "
                         f"got {m.shape}, {h.shape}")
    fig, (ax,) = _figure(1, panel_size=(5.5, 4.0))
    ax.plot(m, h, "o-", color=LAYER_COLORS[1], label="this run")
    if reference is not None:
        rm, rh = (np.asarray(v, dtype=float) for v in reference)
        if rm.shape != rh.shape:
            raise ValueError("reference mass and height must have equal shapes")
        ax.plot(rm, rh, "s", mfc="none", color="black", label=reference_label)
    if fit is not None:
        top = max(m.max(), rm.max() if reference is not None else 0.0)
        mm = np.linspace(0.0, top, 200)
        ax.plot(mm, np.asarray(fit(mm)), "--", color=BARRIER_COLOR, label=fit_label)
    if demarcation is not None:
        ax.axvline(demarcation, color="grey", linestyle=":", label=f"m = {demarcation:g} kg")
    ax.set_xlabel("accumulated mass drawn (kg)")
    ax.set_ylabel("draw-column height (m)")
    ax.legend(fontsize="small")
    return fig


def plot_barrier_profiles(profiles: Sequence, *, fits: Sequence | None = None,
                          parabolas: Sequence | None = None,
                          labels: Sequence[str] | None = None) -> Figure:
    """The barrier's centre line after several draws, with Gaussian fits (Figure 10).

    profiles: analysis.BarrierProfile or (x [k], y [k]) pairs [m]; fits: per
    profile an analysis.GaussianFit or None, drawn dashed over the profile's
    x-range; parabolas: per profile an analysis.ParabolaFit or None, drawn
    dotted over the points it was fitted to (where valid).
    """
    items = list(profiles)
    if not items:
        raise ValueError("profiles: need at least one profile")
    for name, extra in (("fits", fits), ("parabolas", parabolas)):
        if extra is not None and len(extra) != len(items):
            raise ValueError(f"expected {len(items)} {name}, got {len(extra)}")
    labels = _labels(labels, len(items), "draw {}")
    fig, (ax,) = _figure(1, panel_size=(6.0, 4.0))
    cmap = colors.LinearSegmentedColormap.from_list("draws", ["#f4a582", "#67001f"])
    for k, prof in enumerate(items):
        x, y = (prof.x, prof.y) if isinstance(prof, analysis.BarrierProfile) else prof
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        c = cmap(k / max(len(items) - 1, 1))
        ax.plot(x, y, "-", color=c, label=labels[k])
        if fits is not None and fits[k] is not None:
            xx = np.linspace(x.min(), x.max(), 300)
            ax.plot(xx, fits[k](xx), "--", color=c, linewidth=0.8)
        if parabolas is not None and parabolas[k] is not None and parabolas[k].valid:
            xx = np.linspace(parabolas[k].x_min, parabolas[k].x_max, 100)
            ax.plot(xx, parabolas[k](xx), ":", color="black", linewidth=1.2)
    from matplotlib.lines import Line2D

    handles, names = ax.get_legend_handles_labels()
    if fits is not None and any(f is not None for f in fits):
        handles.append(Line2D([], [], linestyle="--", color="grey", linewidth=0.8))
        names.append("Gaussian fit")
    if parabolas is not None and any(q is not None and q.valid for q in parabolas):
        handles.append(Line2D([], [], linestyle=":", color="black", linewidth=1.2))
        names.append("parabola fit (bottom)")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("barrier centre line y (m)")
    ax.legend(handles, names, fontsize="small", ncols=2)
    return fig


def plot_cavity(cavities: analysis.Cavity | Sequence[analysis.Cavity], *,
                labels: Sequence[str] | None = None, margin: float = 0.1,
                ncols: int | None = None) -> Figure:
    """The cavity under the barrier at several stages (Figure 11), one panel each.

    Each panel shows the barrier's lower surface, the ore's upper surface and
    the cavity between them filled, within ``margin`` [m] of the cavity (the
    whole profile where there is none); the title gives area and label.
    """
    cs = _as_list(cavities, analysis.Cavity)
    labels = _labels(labels, len(cs), "draw {}")
    fig, axes = _figure(len(cs), ncols, panel_size=(4.5, 3.0), share=False)
    for ax, c, lab in zip(axes, cs, labels):
        ax.plot(c.x, c.barrier_surface, color=BARRIER_COLOR, label="barrier (lower surface)")
        ax.plot(c.x, c.ore_surface, color=LAYER_COLORS[0], label="ore (upper surface)")
        ax.fill_between(c.x, c.ore_surface, c.barrier_surface, where=c.mask,
                        color="#1b1b1b", alpha=0.6, label="cavity")
        if c.n_regions:
            ax.set_xlim(c.x_min - margin, c.x_max + margin)
            inside = (c.x >= c.x_min - margin) & (c.x <= c.x_max + margin)
            lo = c.ore_surface[inside].min()
            hi = c.barrier_surface[inside].max()
            ax.set_ylim(lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo))
        else:
            # Without a cavity the two surfaces touch: show them at a scale
            # comparable to a cavity's rather than zoomed on the roughness.
            ax.set_ylim(c.ore_surface.min() - 0.5 * margin, c.barrier_surface.max() + 0.5 * margin)
        title = f"{lab}: {c.label}"
        if c.n_regions:
            title += f", {c.area * 1e4:.1f} cm$^2$"
        ax.set_title(title)
        _xy_label(ax)
    axes[0].legend(fontsize="x-small")
    return fig


def animate_draw(frames: Sequence[Snapshot], *, walls: Sequence[WallSegment] | None = None,
                 opened: Sequence[int] = (), interval_ms: int = 200) -> animation.FuncAnimation:
    """An animation of the draw, one frame per snapshot, coloured as Figure 4.

    The particle count may change between frames (drawn particles leave, fill
    arrives). The axes' limits cover all frames. Returns the FuncAnimation;
    save it with ``anim.save(path, writer=animation.PillowWriter(fps=5))``.
    """
    snaps = _as_list(frames, Snapshot)
    fig, (ax,) = _figure(1, panel_size=(5.0, 4.5))
    _walls(ax, walls, opened)
    _limits(ax, np.concatenate([s.positions for s in snaps]),
            np.concatenate([s.radii for s in snaps]), walls)
    ax.set_aspect("equal")
    _xy_label(ax)
    state = {"disks": None}

    def draw(k):
        if state["disks"] is not None:
            state["disks"].remove()
        s = snaps[k]
        state["disks"] = _disks(ax, s.positions, s.radii, s.colors())
        ax.set_title(s.label)
        return (state["disks"],)

    return animation.FuncAnimation(fig, draw, frames=len(snaps), init_func=lambda: draw(0),
                                   interval=interval_ms, blit=False, repeat=False)
