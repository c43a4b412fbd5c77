import numpy as np
import pytest
from matplotlib import animation
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.figure import Figure

from jaxdraw.draw import analysis, geometry, plots

OUTLINE = geometry.ModelOutline()
WALLS = geometry.walls(OUTLINE)


def small_scene(rng, n_ore=300, n_barrier=20, n_fill=30):
    ore = np.c_[rng.uniform(0.05, 1.63, n_ore), rng.uniform(0.1, 1.25, n_ore)]
    bar = np.c_[np.linspace(0.02, 1.66, n_barrier), np.full(n_barrier, 1.30)]
    fill = np.c_[rng.uniform(0.05, 1.63, n_fill), rng.uniform(1.33, 1.5, n_fill)]
    pos = np.concatenate([ore, bar, fill])
    radii = np.concatenate([np.full(n_ore, 0.008), np.full(n_barrier, 0.015),
                            np.full(n_fill, 0.008)])
    kind = np.repeat([0, 1, 2], [n_ore, n_barrier, n_fill])
    return pos, radii, kind


def snapshot(rng, label=""):
    pos, radii, kind = small_scene(rng)
    return plots.Snapshot(pos, radii, analysis.layer_index(pos[:, 1], 0.16),
                          is_barrier=kind == 1, is_fill=kind == 2, label=label)


def saved_png(fig, tmp_path, name):
    path = tmp_path / f"{name}.png"
    fig.savefig(path)
    assert path.stat().st_size > 1000
    return path


def collections_of(ax, kind):
    return [c for c in ax.collections if isinstance(c, kind)]


def test_marked_layers(tmp_path):
    rng = np.random.default_rng(0)
    snaps = [snapshot(rng, "before"), snapshot(rng, "draw 5")]
    fig = plots.plot_marked_layers(snaps, walls=WALLS, opened=(12,))
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 2
    for ax, s in zip(fig.axes, snaps):
        (disks,) = collections_of(ax, EllipseCollection)
        assert len(disks.get_offsets()) == len(s.radii)
        (walls,) = collections_of(ax, LineCollection)
        assert len(walls.get_segments()) == 23
    assert fig.axes[1].get_title() == "draw 5"
    saved_png(fig, tmp_path, "layers")


def test_snapshot_colours_and_validation():
    s = plots.Snapshot(np.zeros((4, 2)), np.ones(4), np.array([0, 1, 2, 3]),
                       is_barrier=[False, False, True, False], is_fill=[False, False, False, True])
    rgba = s.colors()
    assert not np.allclose(rgba[0], rgba[1])
    # Layers alternate: 0 and 2 share a colour, 1 and 3 another.
    alt = plots.Snapshot(np.zeros((4, 2)), np.ones(4), np.array([0, 1, 2, 3])).colors()
    assert np.allclose(alt[0], alt[2]) and np.allclose(alt[1], alt[3])
    assert np.allclose(rgba[1], alt[1])
    assert np.allclose(rgba[2], plots.colors.to_rgba(plots.BARRIER_COLOR))
    assert np.allclose(rgba[3], plots.colors.to_rgba(plots.FILL_COLOR))
    with pytest.raises(ValueError, match="radii"):
        plots.Snapshot(np.zeros((4, 2)), np.ones(3), np.zeros(4, int))
    with pytest.raises(ValueError, match="layer"):
        plots.Snapshot(np.zeros((4, 2)), np.ones(4), np.zeros(4))
    with pytest.raises(ValueError, match="finite"):
        plots.Snapshot(np.full((1, 2), np.nan), np.ones(1), np.zeros(1, int))


def test_draw_column(tmp_path):
    rng = np.random.default_rng(1)
    pos, radii, _ = small_scene(rng)
    axis = 0.84
    dist = np.hypot((pos[:, 0] - axis) / 0.3, pos[:, 1] / 1.0)
    drawn = [np.nonzero(dist < s)[0] for s in (0.3, 0.6, 0.9)]
    edges = np.linspace(0, 1.3, 14)
    bounds = [analysis.column_boundary(pos[d], radii[d], axis, edges) for d in drawn]
    fig = plots.plot_draw_column(pos, radii, drawn, boundaries=bounds, walls=WALLS)
    assert len(fig.axes) == 3
    for ax, d in zip(fig.axes, drawn):
        faint, solid = collections_of(ax, EllipseCollection)
        assert len(solid.get_offsets()) == len(d)
        assert len(faint.get_offsets()) + len(d) == len(pos)
        assert len(ax.lines) == 1
    # Boolean masks work as well as indices.
    mask = np.zeros(len(pos), bool)
    mask[drawn[0]] = True
    fig2 = plots.plot_draw_column(pos, radii, [mask])
    assert len(fig2.axes) == 1
    saved_png(fig, tmp_path, "column")

    fig = plots.plot_column_boundaries(bounds, labels=["a", "b", "c"], walls=WALLS)
    (ax,) = fig.axes
    assert len(ax.lines) == 3
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["a", "b", "c"]
    saved_png(fig, tmp_path, "boundaries")
    with pytest.raises(ValueError, match="labels"):
        plots.plot_column_boundaries(bounds, labels=["a"])


def test_column_height(tmp_path):
    from calibration import castro
    from jaxdraw.draw.paper import TABLE_6

    mass, height = TABLE_6.accumulated_mass, 0.01 * TABLE_6.column_height
    fit = castro.fit_table_6()
    m = mass[::3]
    fig = plots.plot_column_height(m, height[::3], reference=(mass, height), reference_label="paper, Table 6",
                                   fit=lambda mm: 0.01 * castro.column_height(fit.params, mm),
                                   demarcation=1403)
    (ax,) = fig.axes
    assert len(ax.lines) == 4      # run, reference, fit, demarcation
    assert "paper, Table 6" in [t.get_text() for t in ax.get_legend().get_texts()]
    assert len(ax.lines[0].get_xdata()) == len(m)
    saved_png(fig, tmp_path, "height")
    assert len(plots.plot_column_height([1.0], [0.1]).axes[0].lines) == 1
    with pytest.raises(ValueError, match="equal length"):
        plots.plot_column_height([1.0, 2.0], [0.1])


def test_barrier_profiles(tmp_path):
    x = np.linspace(0.015, 1.665, 56)
    ys = [analysis.gaussian_sag(x, 1.3, a, 0.84, 0.2) for a in (0.0, 0.1, 0.3)]
    fits = [analysis.fit_gaussian_profile(x, y) for y in ys]
    prof = analysis.barrier_profile(np.c_[x, ys[2]], np.full(x.size, 0.015))
    parabolas = [analysis.fit_parabola_bottom(x, y, f) for x, y, f in zip([x] * 3, ys, fits)]
    assert [p.valid for p in parabolas] == [False, True, True]
    fig = plots.plot_barrier_profiles([(x, ys[0]), (x, ys[1]), prof], fits=fits,
                                      parabolas=parabolas)
    (ax,) = fig.axes
    assert len(ax.lines) == 8      # 3 profiles, 3 Gaussians, 2 valid parabolas
    np.testing.assert_allclose(ax.lines[5].get_ydata(), ys[2])
    saved_png(fig, tmp_path, "barrier")
    assert len(plots.plot_barrier_profiles([(x, ys[0])]).axes[0].lines) == 1


def test_cavity(tmp_path):
    r = 0.002
    xb = np.arange(0, 1.68, r)
    bar = np.c_[xb, np.full(xb.size, 0.5 + r)]
    xo = np.arange(0, 1.68, r / 2)
    tri = 0.5 - 0.06 * np.clip(1 - np.abs(xo - 0.84) / 0.2, 0, None)
    ore = np.c_[xo, tri - r]
    flat_ore = np.c_[xo, np.full(xo.size, 0.5 - r)]
    cs = [analysis.cavity(bar, np.full(xb.size, r), o, np.full(xo.size, r))
          for o in (flat_ore, ore)]
    assert [c.label for c in cs] == ["none", "triangle"]
    fig = plots.plot_cavity(cs, labels=["early", "late"])
    assert len(fig.axes) == 2
    for ax in fig.axes:
        assert len(ax.lines) == 2 and len(ax.collections) == 1
    assert "triangle" in fig.axes[1].get_title()
    lo, hi = fig.axes[1].get_xlim()
    assert lo > 0.5 and hi < 1.2   # zoomed on the cavity
    saved_png(fig, tmp_path, "cavity")


def test_animate_draw(tmp_path):
    rng = np.random.default_rng(3)
    frames = [snapshot(rng, f"frame {k}") for k in range(3)]
    # Particle counts may differ between frames.
    s = frames[1]
    frames[1] = plots.Snapshot(s.positions[:-10], s.radii[:-10], s.layer[:-10],
                               s.is_barrier[:-10], s.is_fill[:-10], s.label)
    anim = plots.animate_draw(frames, walls=WALLS, interval_ms=50)
    assert isinstance(anim, animation.FuncAnimation)
    path = tmp_path / "draw.gif"
    anim.save(path, writer=animation.PillowWriter(fps=5), dpi=30)
    assert path.stat().st_size > 1000
    from PIL import Image
    with Image.open(path) as im:
        assert im.n_frames == 3
    fig = anim._fig
    (disks,) = collections_of(fig.axes[0], EllipseCollection)
    assert len(disks.get_offsets()) == len(frames[-1].radii)


@pytest.mark.parametrize("panels", [1, 2, 3])
def test_the_figure_key_lies_inside_the_figure(panels):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    rng = np.random.default_rng(1)
    fig = plots.plot_marked_layers([snapshot(rng, f"draw {i}") for i in range(panels)], walls=WALLS, opened=(12,))
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    (key,) = fig.legends
    box = key.get_window_extent(canvas.get_renderer())
    assert 0.0 <= box.x0 and box.x1 <= fig.bbox.x1 and 0.0 <= box.y0
    for ax in fig.axes:  # and below the panels, not over them
        assert box.y1 <= ax.get_window_extent().y0 + 1.0
