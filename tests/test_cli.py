"""``jaxdraw simulate SCENE --out DIR``, called in-process: the files it writes,
their shapes, dtypes and meanings, the precision override, the sink record, the
dt warning, and that bad scenes and failed runs leave no half-written output.

Every run compiles once (a couple of seconds), so the runs are few, tiny and
shared by module-scoped fixtures."""

import contextlib
import io
import json
import math
import os
import subprocess
import sys
import stat
import textwrap
from pathlib import Path

import numpy as np
import pytest
from conftest import strict_json

from jaxdraw.engine import simulate
from jaxdraw.cli import _write_atomically, main
from jaxdraw.engine.scenefile import load_scene

ROOT = Path(__file__).resolve().parents[1]
ARRAYS = ("time", "position", "velocity", "angular_velocity", "alive", "radius", "removed_time")
SUMMARY = ("dt", "steps", "particles", "wall_seconds", "particle_steps_per_second", "precision")

# Two disks about to meet head-on, and a third just above a sink, falling.
DROP_Y, DROP_V = 0.002, 5.0
TINY = f"""
[simulation]
duration = 1e-3
output_interval = 2e-4

[materials.ore]
kn = 5e7
ks = 5e7
friction = 0.5
density = 2800.0

[[particles]]
material = "ore"
position = [[0.0, 0.1], [0.0201, 0.1], [0.3, {DROP_Y}]]
radius = [0.01, 0.01, 0.008]
velocity = [[1.0, 0.0], [-1.0, 0.0], [0.0, {-DROP_V}]]

[[sinks]]
region = [0.2, -0.1, 0.4, 0.0]
"""

# Two free disks far apart: nothing to make a too-large step unstable.
APART = """
[simulation]
duration = 1e-3
output_interval = 5e-4
gravity = [0.0, 0.0]
{dt}
{domain}

[materials.ore]
kn = 5e7
ks = 5e7
density = 2800.0

[[particles]]
material = "ore"
position = [[0.0, 0.0], [0.1, 0.0]]
radius = 0.01
velocity = [[{speed}, 0.0], [0.0, 0.0]]
"""

BAD_SCENE = TINY.replace("radius = [0.01, 0.01, 0.008]", "radius = [0.01, -0.01, 0.008]")
BAD_FIELD = "particles[0].radius"


def cli(*args):
    """main([...]) with its stdout and stderr captured (usable in module fixtures)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(["simulate", *map(str, args), "--no-progress"])
    return rc, out.getvalue(), err.getvalue()


class Run:
    def __init__(self, scene, out, rc, stdout, stderr):
        self.scene, self.out, self.rc, self.stdout, self.stderr = scene, out, rc, stdout, stderr
        self.npz = dict(np.load(out / "trajectory.npz")) if (out / "trajectory.npz").exists() else None
        self.summary = strict_json((out / "summary.json").read_text()) if (out / "summary.json").exists() else None


def simulate_cli(base, text_or_path, *extra, name="run"):
    base.mkdir(parents=True, exist_ok=True)
    if isinstance(text_or_path, Path):
        scene = text_or_path
    else:
        scene = base / f"{name}.toml"
        scene.write_text(textwrap.dedent(text_or_path))
    out = base / f"{name}-out"
    rc, stdout, stderr = cli(scene, "--out", out, *extra)
    return Run(scene, out, rc, stdout, stderr)


@pytest.fixture(scope="module")
def tiny64(tmp_path_factory):
    return simulate_cli(tmp_path_factory.mktemp("tiny64"), TINY, name="tiny")


@pytest.fixture(scope="module")
def tiny32(tmp_path_factory):
    return simulate_cli(tmp_path_factory.mktemp("tiny32"), TINY, "--precision", "float32", name="tiny")


@pytest.fixture(scope="module")
def two_disks(tmp_path_factory):
    return simulate_cli(tmp_path_factory.mktemp("two"), ROOT / "examples" / "two_disks.toml", name="two")


def critical_dt(tmp_path, text):
    path = tmp_path / "probe.toml"
    path.write_text(textwrap.dedent(text))
    return simulate.estimate_dt(load_scene(path))


@pytest.fixture(scope="module")
def hot_dt(tmp_path_factory):
    """A user dt 1.5x the critical estimate, into a DIR that holds an earlier result."""
    base = tmp_path_factory.mktemp("hot")
    crit = critical_dt(base, APART.format(dt="", domain="", speed=0.0))
    dt = 1.5 * crit
    out = base / "hot-out"
    out.mkdir()
    (out / "summary.json").write_text('{"stale": "an earlier run of ours, to be replaced"}')
    run = simulate_cli(base, APART.format(dt=f"dt = {dt!r}", domain="", speed=0.0), name="hot")
    run.dt, run.crit = dt, crit
    return run


# ------------------------------------------------------------------ output files


@pytest.mark.parametrize("which", ["tiny64", "tiny32"])
def test_simulate_writes_trajectory_and_summary(request, which):
    run = request.getfixturevalue(which)
    assert run.rc == 0, run.stderr
    assert sorted(p.name for p in run.out.iterdir()) == ["summary.json", "trajectory.npz"]
    # nothing left beside DIR (the temporary folder was moved into place)
    assert sorted(p.name for p in run.out.parent.iterdir()) == ["tiny-out", "tiny.toml"]
    d, s = run.npz, run.summary
    for key in ARRAYS:
        assert key in d, key
    for key in SUMMARY:
        assert key in s, key
    n = 3
    f = len(d["time"])
    assert d["position"].shape == (f, n, 2)
    assert d["velocity"].shape == (f, n, 2)
    assert d["angular_velocity"].shape == (f, n)
    assert d["alive"].shape == (f, n) and d["alive"].dtype == bool
    assert d["radius"].shape == (n,)
    assert d["removed_time"].shape == (n,)
    assert s["particles"] == n
    assert s["precision"] == ("float32" if which == "tiny32" else "float64")
    assert s["wall_seconds"] > 0
    assert s["particle_steps_per_second"] > 0 and math.isfinite(s["particle_steps_per_second"])
    assert isinstance(s["steps"], int) and s["steps"] > 0
    if "run_seconds" in s:
        assert s["particle_steps_per_second"] == pytest.approx(n * s["steps"] / s["run_seconds"], rel=1e-6)
        assert s["wall_seconds"] >= s["run_seconds"]


@pytest.mark.parametrize("which", ["tiny64", "tiny32"])
def test_frames_follow_duration_and_output_interval(request, which):
    run = request.getfixturevalue(which)
    t, s = run.npz["time"].astype(float), run.summary
    duration, interval, dt = 1e-3, 2e-4, s["dt"]
    f = len(t)
    spacing = np.diff(t)
    assert t[0] == 0.0
    np.testing.assert_allclose(spacing, spacing[0], rtol=1e-6)
    # a frame every output_interval, to within the time step it is made of
    assert abs(spacing[0] - interval) <= 0.5 * dt * (1 + 1e-6)
    steps_per_frame = round(spacing[0] / dt)
    assert spacing[0] == pytest.approx(steps_per_frame * dt, rel=1e-6)
    # the frames cover the duration and stop at the first frame past it
    assert t[-1] >= duration * (1 - 1e-9)
    assert t[-1] - spacing[0] < duration
    assert f == math.ceil(duration / spacing[0] - 1e-9) + 1
    assert abs((f - 1) - duration / interval) <= 1
    assert s["steps"] == (f - 1) * steps_per_frame
    assert t[-1] == pytest.approx(s["steps"] * dt, rel=1e-6)


def test_initial_frame_is_the_scene(tiny64):
    d = tiny64.npz
    np.testing.assert_array_equal(d["position"][0], [[0.0, 0.1], [0.0201, 0.1], [0.3, DROP_Y]])
    np.testing.assert_array_equal(d["velocity"][0], [[1.0, 0.0], [-1.0, 0.0], [0.0, -DROP_V]])
    np.testing.assert_array_equal(d["angular_velocity"][0], 0.0)
    np.testing.assert_array_equal(d["radius"], [0.01, 0.01, 0.008])
    assert d["alive"][0].all()


def test_auto_dt_is_the_safety_factor_times_the_estimate(tiny64, tmp_path):
    crit = critical_dt(tmp_path, TINY)
    # The safety factor times the estimate, shortened to a whole number of
    # steps per output interval.
    interval = tiny64.npz["time"][1] - tiny64.npz["time"][0]
    assert tiny64.summary["dt"] == pytest.approx(interval / math.ceil(interval / (0.8 * crit)), rel=1e-9)
    assert tiny64.summary["dt"] <= 0.8 * crit
    # no warning for the automatic step
    assert "warning" not in tiny64.stderr.lower()


def test_precision_override_makes_float32_arrays(tiny32, tiny64):
    d = tiny32.npz
    for key in ("position", "velocity", "angular_velocity", "radius", "removed_time"):
        assert d[key].dtype == np.float32, key
    for key in ("position", "velocity", "angular_velocity", "radius", "removed_time"):
        assert tiny64.npz[key].dtype == np.float64, key
    # the same run, to float32 accuracy
    assert len(d["time"]) == len(tiny64.npz["time"])
    np.testing.assert_allclose(d["position"], tiny64.npz["position"], rtol=0, atol=1e-5)
    np.testing.assert_allclose(d["velocity"], tiny64.npz["velocity"], rtol=0, atol=1e-3)


# ------------------------------------------------------------------ sinks


@pytest.mark.parametrize("which", ["tiny64", "tiny32"])
def test_sink_removes_the_falling_disk_and_records_when(request, which):
    run = request.getfixturevalue(which)
    d, dt = run.npz, run.summary["dt"]
    removed = d["removed_time"].astype(float)
    assert np.isnan(removed[:2]).all()
    assert np.isfinite(removed[2])
    # the centre reaches the sink's top (y = 0) after DROP_Y / DROP_V, at the
    # end of the step that crosses it (gravity adds well under a step here)
    t_hit = DROP_Y / DROP_V
    assert t_hit - 1e-6 <= removed[2] <= t_hit + dt + 1e-6
    t = d["time"].astype(float)
    assert d["alive"][:, :2].all()
    np.testing.assert_array_equal(d["alive"][:, 2], t < removed[2] - 0.5 * dt)
    assert not d["alive"][-1, 2]
    # removed where it entered the sink, and kept there
    after = t >= removed[2]
    y = d["position"][after, 2, 1]
    assert np.all(y <= 0.0) and np.all(y > -DROP_V * 2 * dt)
    np.testing.assert_array_equal(d["position"][after, 2], d["position"][after][:1, 2].repeat(after.sum(), 0))
    if "removed" in run.summary:
        assert run.summary["removed"] == 1


# ------------------------------------------------------------------ time step warning


def test_user_dt_above_the_estimate_warns_and_is_used(hot_dt):
    assert hot_dt.rc == 0, hot_dt.stderr
    assert "warning" in hot_dt.stderr.lower()
    assert "critical" in hot_dt.stderr.lower()
    assert hot_dt.summary["dt"] == pytest.approx(hot_dt.dt, rel=1e-12)


def test_existing_dir_is_replaced_on_success(hot_dt):
    assert hot_dt.rc == 0
    assert sorted(p.name for p in hot_dt.out.iterdir()) == ["summary.json", "trajectory.npz"]
    siblings = sorted(p.name for p in hot_dt.out.parent.iterdir())
    assert siblings == ["hot-out", "hot.toml", "probe.toml"]


# ------------------------------------------------------------------ failures


def previous_dir(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "trajectory.npz").write_bytes(b"an earlier result")
    (out / "summary.json").write_text('{"steps": 1}')
    return out


def assert_previous_intact(out):
    assert sorted(p.name for p in out.iterdir()) == ["summary.json", "trajectory.npz"]
    assert (out / "trajectory.npz").read_bytes() == b"an earlier result"
    assert (out / "summary.json").read_text() == '{"steps": 1}'


def test_bad_scene_exits_2_before_any_work_and_writes_nothing(tmp_path, capsys, monkeypatch):
    def no_run(*args, **kwargs):
        raise AssertionError("a bad scene must fail before the run")

    monkeypatch.setattr(simulate, "run", no_run)
    scene = tmp_path / "bad.toml"
    scene.write_text(BAD_SCENE)
    out = tmp_path / "new" / "out"
    rc = main(["simulate", str(scene), "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2
    assert BAD_FIELD in err
    assert not out.exists() and not out.parent.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_bad_scene_leaves_a_previous_dir_intact(tmp_path, capsys):
    out = previous_dir(tmp_path)
    scene = tmp_path / "bad.toml"
    scene.write_text(BAD_SCENE)
    rc = main(["simulate", str(scene), "--out", str(out), "--no-progress"])
    assert rc == 2
    assert BAD_FIELD in capsys.readouterr().err
    assert_previous_intact(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml", "out"]


def test_missing_scene_file_exits_2(tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["simulate", str(tmp_path / "absent.toml"), "--out", str(out), "--no-progress"])
    assert rc == 2
    assert "absent.toml" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_failed_run_leaves_a_previous_dir_intact(tmp_path, capsys):
    """A disk that leaves the domain stops the run after it has started; the
    dt above the estimate is reported even though the run fails."""
    crit = critical_dt(tmp_path, APART.format(dt="", domain="", speed=0.0))
    (tmp_path / "probe.toml").unlink()
    text = APART.format(dt=f"dt = {1.5 * crit!r}", domain="domain = [-0.05, -0.05, 0.15, 0.05]", speed=-500.0)
    scene = tmp_path / "escape.toml"
    scene.write_text(textwrap.dedent(text))
    out = previous_dir(tmp_path)
    rc = main(["simulate", str(scene), "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert rc not in (0, 2)
    assert "domain" in err
    assert "critical" in err
    assert_previous_intact(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["escape.toml", "out"]


# ------------------------------------------------------------------ the atomic write


@contextlib.contextmanager
def umask(mask):
    previous = os.umask(mask)
    try:
        yield
    finally:
        os.umask(previous)


def write_new(folder):
    (folder / "summary.json").write_text('{"steps": 2}')
    (folder / "sub").mkdir()


@pytest.mark.parametrize("mask", [0o022, 0o027, 0o002])
@pytest.mark.parametrize("existing", [False, True])
def test_written_folder_has_the_mode_os_makedirs_gives(tmp_path, mask, existing):
    if existing:
        previous_dir(tmp_path)
    with umask(mask):
        os.makedirs(tmp_path / "reference")
        _write_atomically(tmp_path / "out", write_new)
    mode = stat.S_IMODE((tmp_path / "out").stat().st_mode)
    assert mode == stat.S_IMODE((tmp_path / "reference").stat().st_mode) == 0o777 & ~mask
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["sub", "summary.json"]
    assert (tmp_path / "out" / "summary.json").read_text() == '{"steps": 2}'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "reference"]  # nothing left beside it


def test_failing_write_leaves_a_previous_dir_intact(tmp_path):
    out = previous_dir(tmp_path)

    def fail(folder):
        (folder / "summary.json").write_text("half")
        raise RuntimeError("write failed")

    with pytest.raises(RuntimeError, match="write failed"):
        _write_atomically(out, fail)
    assert_previous_intact(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_failing_move_in_leaves_a_previous_dir_intact(tmp_path, monkeypatch):
    """The new folder cannot be moved into place (after the previous one may
    have been moved out of it): the previous one is back, nothing else left."""
    out = previous_dir(tmp_path)
    real_replace = os.replace
    attempts = []

    def replace(src, dst):
        if Path(dst) == out and (Path(src) / "sub").is_dir():  # the new folder going in
            attempts.append(src)
            raise OSError("rename refused")
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(OSError, match="rename refused"):
        _write_atomically(out, write_new)
    monkeypatch.undo()
    assert attempts  # the move in was tried, and failed
    assert_previous_intact(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


# ------------------------------------------------------------------ the shipped example


def test_auto_dt_frames_fall_on_the_output_interval(two_disks):
    t = two_disks.npz["time"]
    interval, duration = 1e-4, 0.01  # examples/two_disks.toml
    np.testing.assert_allclose(np.diff(t), interval, rtol=1e-9)
    assert len(t) == round(duration / interval) + 1


def test_two_disks_example_separate_with_equal_and_opposite_velocities(two_disks):
    assert two_disks.rc == 0, two_disks.stderr
    d = two_disks.npz
    x, v, r = d["position"], d["velocity"], d["radius"]
    v0 = v[0]
    assert v0[0, 0] > 0 > v0[1, 0]
    # equal masses: momentum zero in every frame, motion stays on the x axis
    np.testing.assert_allclose(v[:, 0] + v[:, 1], 0.0, atol=1e-9)
    np.testing.assert_allclose(v[:, :, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(d["angular_velocity"], 0.0, atol=1e-9)
    # they met (overlapped) and came apart again, now moving away from each other
    gap = np.linalg.norm(x[:, 1] - x[:, 0], axis=1) - r.sum()
    assert gap[0] > 0 and gap.min() < 0 and gap[-1] > 0
    assert np.all(np.diff(gap[-5:]) > 0)
    vf = v[-1]
    assert vf[0, 0] < 0 < vf[1, 0]
    assert vf[0, 0] == pytest.approx(-vf[1, 0], rel=1e-9)
    # undamped linear contact: restitution 1, up to the ~10-step resolution of the contact
    assert -vf[0, 0] / v0[0, 0] == pytest.approx(1.0, abs=0.02)
    assert d["alive"].all() and np.isnan(d["removed_time"]).all()


# ------------------------------------------------------------------ never lose a user's files


def _no_run(*args, **kwargs):
    raise AssertionError("the run must not start")


@pytest.mark.parametrize("where", ["named", "cwd"])
def test_simulate_refuses_a_folder_holding_files_of_the_user(tmp_path, capsys, monkeypatch, where):
    monkeypatch.setattr(simulate, "run", _no_run)
    out = tmp_path / "thesis"
    (out / "chapters").mkdir(parents=True)
    (out / "thesis.txt").write_text("two years of work")
    (out / "summary.json").write_text('{"steps": 1}')
    if where == "cwd":
        monkeypatch.chdir(out)
    rc = main(["simulate", str(ROOT / "examples" / "two_disks.toml"), "--out", "." if where == "cwd" else str(out),
               "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "Traceback" not in err
    assert "chapters" in err and "thesis.txt" in err
    assert (out / "thesis.txt").read_text() == "two years of work" and (out / "chapters").is_dir()
    assert sorted(p.name for p in out.iterdir()) == ["chapters", "summary.json", "thesis.txt"]


def test_simulate_checks_that_it_can_write_before_running(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(simulate, "run", _no_run)
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    rc = main(["simulate", str(ROOT / "examples" / "two_disks.toml"), "--out", str(blocker / "out"),
               "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("error:") and "\n" not in err


def test_draw_refuses_a_folder_holding_files_of_the_user(tmp_path, capsys):
    (tmp_path / "notes.md").write_text("mine")
    assert main(["draw", "--out", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "notes.md" in err and (tmp_path / "notes.md").read_text() == "mine"


def test_the_compilation_cache_fills_its_folder_unless_turned_off(tmp_path):
    """--no-cache holds even where a parent process turned the cache on (JAX's variables are inherited)."""
    scene = ROOT / "examples" / "two_disks.toml"
    inherited = tmp_path / "inherited"
    for flag, cache in (("--no-cache", tmp_path / "off"), (None, tmp_path / "on")):
        env = dict(os.environ, JAXDRAW_CACHE_DIR=str(cache), JAX_COMPILATION_CACHE_DIR=str(inherited))
        argv = [sys.executable, "-m", "jaxdraw.cli", "simulate", str(scene), "--out", str(tmp_path / f"out-{cache.name}"),
                "--no-progress"] + ([flag] if flag else [])
        done = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=600)
        assert done.returncode == 0, done.stderr
        entries = list(cache.rglob("*")) if cache.exists() else []
        assert bool(entries) == (flag is None), (flag, entries[:3])
        assert not inherited.exists() or not any(inherited.iterdir()), flag


def test_help_imports_no_jax():
    done = subprocess.run([sys.executable, "-c", "import sys; from jaxdraw import cli\n"
                           "try:\n    cli.main(['draw', '--help'])\nexcept SystemExit:\n    pass\n"
                           "print('jax' in sys.modules)"], capture_output=True, text=True, timeout=120)
    assert done.stdout.strip().endswith("False"), done.stdout + done.stderr
