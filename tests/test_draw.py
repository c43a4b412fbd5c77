"""The draw on a tiny scene: the stages, the books, resume, the results folder.

One module-scoped run (a 0.24 m model with one drawpoint, ~100 ore disks,
three draws of 0.1 s) serves every test; it compiles once. The resume test
compiles once more.
"""

import csv
import json
import math
import pickle
import re

import numpy as np
import pytest
from conftest import strict_json, tiny_setup

from jaxdraw import cli
from jaxdraw.draw import checkpoints, comparison, files, output, run as draw, scenes, tables
from jaxdraw.draw.scenes import BARRIER, ORE, ORE_DEPOSIT, WASTE


def host(run):
    s = run.state
    return np.asarray(s.alive), np.asarray(s.position, float), np.asarray(s.radius, float), np.asarray(s.material)


@pytest.fixture(scope="module")
def tiny():
    run = draw.DrawRun(tiny_setup())
    seen = {}
    run.generate_and_deposit()
    seen["deposited"] = host(run)
    run.trim()
    seen["trimmed"] = host(run)
    run.lay_barrier()
    seen["barrier_laid_at"] = np.asarray(run.state.position, float)[run.layout.barrier_slots]
    run.settle()
    run.mark_layers()
    seen["ready"] = host(run)
    run.draw()
    seen["after_1"] = pickle.dumps(run.checkpoint())
    for _ in run.draws():
        pass
    return run, seen


def test_trim_leaves_no_ore_above_the_trim_height(tiny):
    run, seen = tiny
    top = run.setup.outline.ore_height
    ore = np.zeros(run.layout.capacity, bool)
    ore[run.layout.ore_slots] = True
    alive, pos, rad, mat = seen["deposited"]
    assert np.any(alive & ore & (pos[:, 1] + rad > top))  # the deposit stood above it
    assert np.all(mat[alive & ore] == ORE_DEPOSIT)
    alive, pos, rad, mat = seen["trimmed"]
    assert np.all(pos[alive, 1] + rad[alive] <= top)
    assert np.all(mat[alive & ore] == ORE)  # reset to Table 2
    assert int(np.sum(alive & ore)) == run.stage_info["trim"]["remaining"]
    assert not np.any(alive[run.layout.barrier_slots])


def test_barrier_is_laid_on_the_surface_and_bonded(tiny):
    run, seen = tiny
    alive, pos, rad, _ = seen["trimmed"]
    laid = seen["barrier_laid_at"]
    rb = run.setup.barrier_radius
    ore = np.flatnonzero(alive)
    gap = np.linalg.norm(laid[:, None] - pos[None, ore], axis=-1) - (rb + rad[ore])[None]
    # Each barrier disk is dropped onto the ore and laid 1e-3 rb above the
    # point where it touches (float32 rounding of the positions aside).
    nearest = gap.min(axis=1)
    assert nearest.min() >= 0 and nearest.max() <= 2e-3 * rb
    bonds = run.state.bonds
    assert bool(np.all(np.asarray(bonds.intact)))
    assert np.all(np.asarray(run.state.alive)[run.layout.barrier_slots])


def test_mass_balance_after_every_draw(tiny):
    run, _ = tiny
    assert len(run.records) == 3
    p = run.particles
    for r in run.records:
        barrier_drawn = p.mass[(p.drawn_draw > 0) & (p.drawn_draw <= r.draw) & (p.material == BARRIER)].sum()
        assert run.initial_mass + r.filled_mass == pytest.approx(r.remaining_mass + r.accumulated_mass + barrier_drawn,
                                                                 rel=1e-12)
    # The books agree with the engine's state at the end.
    alive, _, rad, mat = host(run)
    in_model = alive & (run.slot_id >= 0)
    density = np.asarray([2800.0, 2800.0, 2000.0, 2800.0, 0.0])
    engine = float(np.sum(density[mat[in_model]] * math.pi * rad[in_model] ** 2 * run.setup.thickness))
    assert engine == pytest.approx(run.records[-1].remaining_mass, rel=1e-12)
    assert np.all(alive == (run.slot_id >= 0))  # no disk alive that the books do not hold, and the reverse


def test_every_drawn_particle_is_recorded_once(tiny):
    run, _ = tiny
    p = run.particles
    drawn = np.flatnonzero(p.drawn)
    assert len(drawn) == run.records[-1].drawn_particles > 0
    assert not np.isin(drawn, run.slot_id).any()  # none of them is still in a slot
    held = run.slot_id[run.slot_id >= 0]
    assert len(np.unique(held)) == len(held)
    np.testing.assert_array_equal(np.sort(np.concatenate([held, drawn])), np.arange(len(p)))
    counts = [r.drawn_particles for r in run.records]
    assert counts == sorted(counts)
    for r in run.records:
        in_draw = p.drawn_draw == r.draw
        assert in_draw.sum() == r.drawn_particles - (counts[r.draw - 2] if r.draw > 1 else 0)
        t = p.drawn_time[in_draw]
        assert np.all((t > (r.draw - 1) * run.setup.draw_interval - 1e-9) & (t <= r.time + 1e-9))


def test_draw_drains_ore_through_the_opened_drawpoint(tiny):
    run, _ = tiny
    masses = [r.accumulated_mass for r in run.records]
    assert masses[-1] > 0 and masses == sorted(masses)
    p = run.particles
    drawn = p.drawn
    assert np.all(p.material[drawn] == ORE)  # the barrier holds the waste back
    # The first disks drawn lay lowest, just above the opening.
    first = drawn & (p.drawn_draw == 1)
    x0, y0 = p.x0[first].T
    assert np.all(np.abs(x0 - run.layout.drawpoint_x) < run.setup.outline.drawpoint_half_width + 0.1)
    assert y0.min() < run.setup.outline.ridge_height
    assert run.records[-1].column_height > y0.min()
    remove_at = np.asarray(run.draw_params.wall_remove_at)
    opened = run.layout.drawpoint - 1
    assert remove_at[opened] == pytest.approx(run.open_time)
    assert np.all(np.isinf(np.delete(remove_at, opened)))


def test_synchronous_filling_follows_the_mass_drawn(tiny):
    run, _ = tiny
    s = run.setup
    p = run.particles
    disk = s.ore_disk_mass()
    for r in run.records:
        assert r.accumulated_mass - s.fill_mass - disk <= r.filled_mass <= r.accumulated_mass + 1e-9
    waste = p.material == WASTE
    assert waste.any()
    # Generated above the barrier, which then lay at its initial height or below.
    barrier_top = (p.x0[p.material == BARRIER, 1] + s.barrier_radius).max()
    assert p.x0[waste, 1].min() > barrier_top - 2 * s.barrier_radius


def test_resume_ends_with_the_same_results(tiny):
    run, seen = tiny
    data = pickle.loads(seen["after_1"])
    resumed = draw.DrawRun.restore(data)
    assert len(resumed.records) == 1
    before = data["host"]["engine_before"]
    assert before["run_seconds"] > 0 and before["compile_seconds"] > 0
    for _ in resumed.draws():
        pass
    # The engine's clocks go on from the checkpoint's, so particle-steps/s
    # stays the whole run's rate after a resume.
    totals = resumed.summary()
    assert totals["run_seconds"] == pytest.approx(before["run_seconds"] + resumed.runner.run_seconds)
    assert totals["compile_seconds"] == pytest.approx(before["compile_seconds"] + resumed.runner.compile_seconds)
    assert totals["buffer_regrowths"] == before["regrowths"] + resumed.runner.regrowths
    assert resumed.stopped == run.stopped
    assert len(resumed.records) == len(run.records)
    for a, b in zip(run.records, resumed.records):
        for name in ("draw", "time", "draw_mass", "accumulated_mass", "column_height", "drawn_particles",
                     "alive_particles", "filled_particles", "filled_mass", "remaining_mass", "steps", "barrier_sag"):
            assert getattr(a, name) == getattr(b, name), name
        np.testing.assert_array_equal(a.barrier_y, b.barrier_y)
        assert a.cavity.area == b.cavity.area
    for name in draw.Particles.FIELDS:
        np.testing.assert_array_equal(getattr(run.particles, name), getattr(resumed.particles, name))
    for name in ("position", "velocity", "angular_velocity", "alive", "material"):
        np.testing.assert_array_equal(np.asarray(getattr(run.state, name)), np.asarray(getattr(resumed.state, name)))


def test_a_checkpoint_from_before_the_measured_sag_and_flow_gets_them_on_restore(tiny):
    import dataclasses

    run, seen = tiny
    data = pickle.loads(seen["after_1"])
    data["host"]["records"] = [dataclasses.replace(r, barrier_sag=math.nan, flowed_mass=math.nan)
                               for r in data["host"]["records"]]
    restored = draw.DrawRun.restore(data)
    assert restored.records[0].barrier_sag == pytest.approx(run.records[0].barrier_sag, abs=1e-12)
    assert restored.records[0].flowed_mass == pytest.approx(run.records[0].flowed_mass, abs=1e-9)
    assert run.records[0].flowed_mass <= run.records[0].draw_mass


def test_a_legacy_pickle_is_refused_and_converts_once_to_the_same_run(tiny, tmp_path):
    """A checkpoint pickled by an older jaxdraw (its classes named by their old
    modules: jaxdraw.draw, jaxdraw.paper, jaxdraw.simulate, ...) is not loaded:
    the error names the conversion, which then gives the same run."""
    from test_checkpoints import pickled_before_the_layers

    run, seen = tiny
    files.write_atomic(tmp_path / checkpoints.LEGACY_CHECKPOINT,
                       pickled_before_the_layers(pickle.loads(seen["after_1"])))
    with pytest.raises(checkpoints.CheckpointError, match="jaxdraw convert-checkpoint"):
        checkpoints.load_checkpoint(tmp_path)
    checkpoints.convert_legacy(tmp_path)
    assert (tmp_path / checkpoints.LEGACY_CHECKPOINT).exists()  # left in place
    restored = draw.DrawRun.restore(checkpoints.load_checkpoint(tmp_path))
    expected = draw.DrawRun.restore(pickle.loads(seen["after_1"]))
    assert restored.setup == expected.setup == run.setup
    assert [r.accumulated_mass for r in restored.records] == [r.accumulated_mass for r in expected.records]
    assert restored.records[0].cavity.label == expected.records[0].cavity.label
    assert type(restored.records[0]) is draw.DrawRecord
    for name in draw.Particles.FIELDS:
        np.testing.assert_array_equal(getattr(restored.particles, name), getattr(expected.particles, name))
    for name in ("position", "velocity", "angular_velocity", "alive", "material"):
        np.testing.assert_array_equal(np.asarray(getattr(restored.state, name)),
                                      np.asarray(getattr(expected.state, name)))


def test_results_folder_follows_the_calibration_contract(tiny, tmp_path):
    from calibration import results

    run, seen = tiny
    files.prepare_folder(tmp_path, resume=False)
    checkpoints.save_checkpoint(run, tmp_path)
    summary = output.write_all(run, tmp_path, extra={"wall_seconds": 1.0})
    with open(tmp_path / "draws.csv") as handle:
        header = next(csv.reader(handle))
    assert tuple(header[:7]) == results.DRAWS_COLUMNS
    read = results.read(tmp_path)
    np.testing.assert_allclose(read.accumulated_mass, [r.accumulated_mass for r in run.records])
    np.testing.assert_allclose(read.column_height, [100 * r.column_height for r in run.records])
    assert read.model_height == pytest.approx(100 * run.setup.outline.ore_height)
    assert read.H0 == pytest.approx(3.54)
    with open(tmp_path / "drawn.csv") as handle:
        ids = [int(row["id"]) for row in csv.DictReader(handle)]
    assert len(ids) == len(set(ids)) == run.records[-1].drawn_particles
    for name in ("fig03_marked_layers.png", "fig04_flow_pattern.png", "fig05_draw_column.png",
                 "fig06_column_boundaries.png", "fig09_column_height.png", "fig10_barrier.png",
                 "fig11_cavity.png", "draw.gif"):
        assert (tmp_path / "figures" / name).stat().st_size > 0, name
    saved = strict_json((tmp_path / "summary.json").read_text())
    for key in ("model_height", "H0", "drawpoint_half_width", "mean_radius", "wall_seconds", "steps", "precision"):
        assert key in saved
    assert saved["steps"] == summary["steps"] == run.steps
    report = (tmp_path / "report.md").read_text()
    assert "1403" in report and "2228" in report
    # The sag is measured from the barrier's level when the draw began, not
    # taken from the Gaussian fit (whose amplitude extrapolates).
    _, ready_pos, _, _ = seen["ready"]
    level = ready_pos[run.layout.barrier_slots, 1].mean()
    with open(tmp_path / "draws.csv") as handle:
        sags = [float(row["barrier_sag"]) for row in csv.DictReader(handle)]
    for r, sag in zip(run.records, sags):
        assert r.barrier_sag == pytest.approx(level - r.barrier_y.min(), abs=1e-6)
        assert sag == pytest.approx(r.barrier_sag, rel=1e-12)
    cleared = np.diff([0.0] + [r.hangup_mass for r in run.records])
    for r, c in zip(run.records, cleared):  # each draw's mass, then the part that flowed by itself
        assert f"\n| {r.draw} | {r.draw_mass:.1f} | {max(r.draw_mass - c, 0.0):.1f} | {r.accumulated_mass:.1f} |" in report
    assert checkpoints.load_checkpoint(tmp_path)["setup"] == run.setup


def test_cli_refuses_a_foreign_folder_and_a_checkpoint_of_another_setup(tiny, tmp_path, capsys):
    run, _ = tiny
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    assert cli.main(["draw", "--out", str(foreign), "--no-progress"]) == 2
    assert (foreign / "notes.txt").exists()
    other = tmp_path / "other"
    files.prepare_folder(other, resume=False)
    checkpoints.save_checkpoint(run, other)  # the tiny setup, not the quick one
    assert cli.main(["draw", "--scene", "quick", "--out", str(other), "--resume", "--no-progress"]) == 2
    assert "different setup" in capsys.readouterr().err


class Interrupted(Exception):
    pass


def test_cli_resume_after_an_interruption_ends_as_an_uninterrupted_run(tiny, tmp_path, monkeypatch):
    run, _ = tiny
    reference = tmp_path / "reference"
    tables.write_tables(run, reference)
    monkeypatch.setitem(scenes.SETUPS, "quick", tiny_setup)  # the tiny scene behind --scene quick
    out = tmp_path / "run"
    save = checkpoints.save_checkpoint

    def save_then_stop_after_draw_1(r, where):
        save(r, where)
        if len(r.records) == 1:
            raise Interrupted

    monkeypatch.setattr(checkpoints, "save_checkpoint", save_then_stop_after_draw_1)
    with pytest.raises(Interrupted):
        cli.main(["draw", "--out", str(out), "--no-progress", "--no-gif"])
    assert not (out / "report.md").exists()
    monkeypatch.setattr(checkpoints, "save_checkpoint", save)
    assert cli.main(["draw", "--out", str(out), "--resume", "--no-progress", "--no-gif", "--vtk"]) == 0
    # ParaView's series holds every snapshot, those from before the interruption too.
    series = (out / "vtk" / "run.pvd").read_text()
    times = sorted({float(t) for t in re.findall(r'timestep="([^"]+)"', series)})
    assert times == pytest.approx(sorted({float(s.time) for s in run.snapshots}))
    for name in re.findall(r'file="([^"]+)"', series):
        assert (out / "vtk" / name).is_file(), name
    for name in ("draws.csv", "column_boundary.csv", "drawn.csv", "particles.csv", "barrier_profile.csv",
                 "barrier_fits.csv", "cavity.csv"):
        assert (out / name).read_text() == (reference / name).read_text(), name
    assert json.loads((out / "summary.json").read_text())["draws"] == len(run.records)


def test_drop_heights_and_fill_placement():
    rng = np.random.default_rng(3)
    r = 0.01
    bed = np.stack([np.linspace(0.01, 0.29, 15), np.full(15, 0.01)], axis=1)
    bed[7, 1] = -0.005  # a dip in the surface
    h = draw.drop_heights(np.array([bed[3, 0], bed[7, 0]]), r, bed, np.full(15, r))
    # Straight above a bed disk the drop stops one diameter above its centre.
    assert h[0] == pytest.approx(bed[3, 1] + 2 * r)
    placed = draw.place_fill(rng, 20, r, bed, np.full(15, r), 0.0, 0.3, gap=1e-4)
    everything = np.concatenate([bed, placed])
    d = np.linalg.norm(placed[:, None] - everything[None], axis=-1)
    d[np.arange(len(placed)), len(bed) + np.arange(len(placed))] = np.inf
    assert d.min() >= 2 * r  # no overlap, with the bed or with each other
    assert placed[:, 0].min() >= r and placed[:, 0].max() <= 0.3 - r
    # The first disk goes to the lowest point: the dip.
    assert abs(placed[0, 0] - bed[7, 0]) < 2 * r
    # Level: the fill spreads across the bed instead of piling up.
    assert placed[:, 1].max() - placed[:, 1].min() < 4 * r


def test_the_draw_ends_when_only_hang_up_clearing_still_yields_ore():
    s = tiny_setup(min_draw_mass=5.0, max_draws=30)
    assert draw.end_reason(s, 3, 10.0, 30.0, 0) is None  # 10 kg flowed by itself
    reason = draw.end_reason(s, 3, 4.0, 36.0, 0)  # 4 kg flowed, 36 kg pulled out
    assert reason is not None and "4 kg by flow" in reason and "36 kg" in reason
    assert "by flow," in draw.end_reason(s, 4, 2.0, 0.0, 0)  # the paper's last draw: 2 kg
    assert "barrier" in draw.end_reason(s, 4, 40.0, 0.0, 1)
    assert "max_draws" in draw.end_reason(s, 30, 40.0, 0.0, 0)
    assert draw.end_reason(s, 29, 40.0, 0.0, 0) is None
    # min_draw_mass = 0 never ends the draw by flow, even when nothing flowed.
    assert draw.end_reason(tiny_setup(min_draw_mass=0.0, max_draws=30), 5, 0.0, 2.25, 0) is None


def _report_rows(report: str) -> list[list[str]]:
    table = report.split("## Per draw")[1].split("## Findings")[0]
    return [[c.strip() for c in line.strip("|").split("|")] for line in table.splitlines()
            if line.startswith("| ") and line[2:3].isdigit()]


def test_the_report_counts_cavities_by_one_threshold_and_prints_only_measured_clocks(tiny, tmp_path):
    from jaxdraw.engine.throughput import PLAUSIBLE_MAX

    run, seen = tiny
    summary = output.write_all(run, tmp_path, figures=False, extra={"wall_seconds": 1.0})
    assert 0 < summary["particle_steps_per_second"] < PLAUSIBLE_MAX and summary["clocks_complete"]
    assert "not measured" in summary["H0_source"]
    report = (tmp_path / "report.md").read_text()
    counted = [r.draw for r in run.records if r.cavity.area >= comparison.least_cavity_area(run)]
    shown = [int(row[0]) for row in _report_rows(report) if row[-2] != "—"]
    assert shown == counted
    if counted:
        assert f"first at draw {counted[0]}" in report

    # A checkpoint that did not keep the engine's clocks: no rate is invented.
    data = pickle.loads(seen["after_1"])
    del data["host"]["engine_before"]
    resumed = draw.DrawRun.restore(data)
    resumed.draw()
    lost = output.write_all(resumed, tmp_path / "lost", figures=False, extra={"wall_seconds": 1.0})
    assert lost["run_seconds"] is None and lost["particle_steps_per_second"] is None
    assert strict_json((tmp_path / "lost" / "summary.json").read_text())["particle_steps_per_second"] is None
    assert "particle-steps/s not known" in (tmp_path / "lost" / "report.md").read_text()
