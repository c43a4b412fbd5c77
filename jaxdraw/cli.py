"""The ``jaxdraw`` command line: a thin layer that owns all file output.

    jaxdraw simulate SCENE.toml --out DIR [--precision float32|float64] [--resume]
                     [--checkpoint-every SECONDS] [--no-progress] [--no-cache]
                     [--vtk] [--contacts] [--plot-history]
    jaxdraw draw [--scene quick|paper] [--out DIR] [--resume] [--precision float32|float64]
                 [--barrier-radius R] [--max-draws N] [--no-progress] [--no-gif] [--vtk]
    jaxdraw convert-checkpoint DIR

``simulate`` writes its results to a temporary folder beside DIR and moves it
into place only when the run has finished, so a failed run leaves no
half-written output; while it runs, DIR/checkpoints/simulate.npz is written
every ``--checkpoint-every`` seconds and when it is stopped, for
``--resume``. Either command replaces only a folder of its own earlier
results. ``draw`` writes into DIR file by file (each file
atomically), with a checkpoint after every stage and draw that ``--resume``
continues from; see :mod:`jaxdraw.draw.output`. Ctrl-C or SIGTERM stops a
draw at the next chunk with a checkpoint and one line that says how to
resume (exit status 128 + the signal's number).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import signal
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Optional

import numpy as np



def _write_atomically(out: Path, write):
    """Make the folder ``out`` with what ``write(folder)`` puts in ``folder``,
    whole or not at all.

    ``write`` fills a new folder made as ``os.makedirs(out)`` would make it
    (mode 0o777 less the umask) inside a private working folder beside
    ``out``; then a previous ``out`` is moved aside into the working folder,
    the new folder moved in, and the previous one deleted with the working
    folder. If ``write`` or a move fails, ``out`` is left as it was (a
    previous one moved back) and the error propagates.
    """
    out = out.resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))  # unique, private (0o700)
    new, old = work / "new", work / "old"
    keep = False
    try:
        new.mkdir()  # not mkdtemp's 0o700: the umask's mode, as os.makedirs would give
        write(new)
        had_old = os.path.lexists(out)
        if had_old:
            os.replace(out, old)
        try:
            os.replace(new, out)
        except BaseException:
            if had_old:
                try:
                    os.replace(old, out)
                except BaseException:
                    keep = True  # never delete the only copy of the previous output
                    print(f"error: could not move the previous {out} back; it is in {old}", file=sys.stderr)
            raise
    finally:
        if not keep:
            shutil.rmtree(work, ignore_errors=True)


class _Stop:
    """SIGINT (Ctrl-C) and SIGTERM ask a run to stop at the next chunk.

    While installed, the first signal only sets :attr:`signal` (the run checks
    it between chunks, saves a checkpoint and exits); a second one exits at
    once (every file is written atomically, so nothing half-written is left).
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signal: Optional[int] = None
        self._previous = {}

    def __call__(self) -> bool:
        return self.signal is not None

    def _handle(self, signum, frame):
        if self.signal is not None:
            raise SystemExit(128 + signum)
        self.signal = signum
        print(f"\n{signal.Signals(signum).name}: stopping at the next chunk (again to stop at once)",
              file=sys.stderr)

    def __enter__(self):
        for sig in self.SIGNALS:
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        return False

    @property
    def exit_code(self) -> int:
        return 128 + (self.signal or signal.SIGINT)


# What a simulate results folder holds: it may replace only a folder of these.
SIMULATE_FILES = ("summary.json", "trajectory.npz", "checkpoints", "history.csv", "history.png", "vtk")
SIMULATE_CHECKPOINT = Path("checkpoints") / "simulate.npz"
SIMULATE_FORMAT = "jaxdraw simulate checkpoint"
SIMULATE_VERSION = 1


def _scene_difference(saved, scene) -> Optional[str]:
    """The first field in which two scenes differ (compared as archived data), or None."""
    from jaxdraw.engine import archive

    for field in dataclasses.fields(scene):
        (ta, aa), (tb, ab) = archive.encode(getattr(saved, field.name)), archive.encode(getattr(scene, field.name))
        if ta != tb or aa.keys() != ab.keys() or not all(
                a.dtype == ab[k].dtype and np.array_equal(a, ab[k], equal_nan=True) for k, a in aa.items()):
            return field.name
    return None


def _save_simulate_checkpoint(path: Path, scene, progress) -> None:
    from jaxdraw.draw.files import write_atomic
    from jaxdraw.engine import archive

    write_atomic(path, archive.dump({"scene": scene, "progress": progress}, SIMULATE_FORMAT, SIMULATE_VERSION))


def _load_simulate_checkpoint(path: Path, scene):
    """The RunProgress saved in ``path``; ValueError if it is not a checkpoint of ``scene``."""
    from jaxdraw.engine import archive

    try:
        data = archive.load(path.read_bytes(), SIMULATE_FORMAT, SIMULATE_VERSION, archive.modules_of("jaxdraw.engine"))
    except (OSError, archive.ArchiveError) as err:
        raise ValueError(f"{path} cannot be read: {err}") from None
    differs = _scene_difference(data["scene"], scene)
    if differs:
        raise ValueError(f"{path} is of another scene: its {differs} differs from this scene's; "
                         "run without --resume to start again")
    return data["progress"]


def cmd_simulate(args) -> int:
    import time

    from jaxdraw.draw.files import check_writable, json_text, refuse_foreign
    from jaxdraw.engine.scene import SceneError
    from jaxdraw.engine.scenefile import load_scene

    out = Path(args.out)
    checkpoint = out / SIMULATE_CHECKPOINT
    try:
        refuse_foreign(out, SIMULATE_FILES, "a simulate run's")
        check_writable(out.parent)
    except OSError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    stop = _Stop()
    again = " ".join(["jaxdraw simulate", str(args.scene), "--out", str(out), "--resume"]
                     + (["--precision", args.precision] if args.precision else []))
    try:  # reading and checking the scene needs no JAX, so its errors come at once
        scene = load_scene(args.scene)
        if args.precision:
            scene = scene.replace(precision=args.precision)
    except SceneError as err:
        print(f"error in scene {args.scene}: {err}", file=sys.stderr)
        return 2
    from jaxdraw.engine.simulate import RunStopped, SimulationError, run

    try:
        resume = None
        if args.resume:
            if not checkpoint.exists():
                print(f"error: no checkpoint {checkpoint} to resume from; run without --resume", file=sys.stderr)
                return 2
            try:
                resume = _load_simulate_checkpoint(checkpoint, scene)
            except ValueError as err:
                print(f"error: {err}", file=sys.stderr)
                return 2
            print(f"resuming after frame {resume.frames_done} of {resume.n_frames} from {checkpoint}",
                  file=sys.stderr)
        saved = [time.monotonic()]

        def on_chunk(progress):
            if args.checkpoint_every > 0 and time.monotonic() - saved[0] >= args.checkpoint_every:
                _save_simulate_checkpoint(checkpoint, scene, progress)
                saved[0] = time.monotonic()

        with stop, warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                result = run(scene, progress=False if args.no_progress else None, resume=resume,
                             on_chunk=on_chunk, should_stop=stop, record_contacts=args.vtk or args.contacts)
            except RunStopped as stopped:
                _save_simulate_checkpoint(checkpoint, scene, stopped.progress)
                p = stopped.progress
                print(f"stopped after frame {p.frames_done} of {p.n_frames} (t = {float(p.state.time):.6g} s); "
                      f"checkpoint saved in {checkpoint}. resume with: {again}", file=sys.stderr)
                return stop.exit_code
            finally:  # a warning (dt above the estimate) matters most when the run fails
                for w in caught:
                    print(f"warning: {w.message}", file=sys.stderr)
    except SceneError as err:
        print(f"error in scene {args.scene}: {err}", file=sys.stderr)
        return 2
    except SimulationError as err:
        print(f"simulation stopped: {err}", file=sys.stderr)
        return 3

    from jaxdraw.engine.trajectory import trajectory_arrays

    def write(tmp: Path):
        np.savez_compressed(tmp / "trajectory.npz", **trajectory_arrays(result))
        summary = dict(result.summary, scene=str(Path(args.scene).resolve()))
        (tmp / "summary.json").write_text(json_text(summary))
        if result.history is not None:
            from jaxdraw.engine.history import csv_text

            (tmp / "history.csv").write_text(csv_text(result.history))
            if args.plot_history:
                from jaxdraw.engine.history import plot

                plot(result.history).savefig(tmp / "history.png", dpi=110)
        if args.vtk:
            from jaxdraw.engine import vtk

            vtk.write_series(tmp / "vtk", result.time, vtk.run_frames(result))

    _write_atomically(out, write)  # replaces the folder, its checkpoint included: the run is whole
    s = result.summary
    rate = s["particle_steps_per_second"]
    print(
        f"{s['steps']} steps of {s['dt']:.3e} s, {s['particles']} particles, {s['precision']}: "
        f"{s['run_seconds']:.2f} s stepping + {s['compile_seconds']:.2f} s compiling, "
        f"{'—' if rate is None else format(rate, '.3g')} particle-steps/s -> {args.out}"
    )
    return 0


def _where(run) -> str:
    """Where a draw stands, for the resume and stop lines."""
    if run.partial:
        return f"in draw {run.partial['number']}"
    return f"after draw {len(run.records)}" if run.records else f"at stage {run.stage!r}"


class _StoppedInStage(Exception):
    """Raised between chunks of stages 1-4 once a stop is asked (their work is redone on resume)."""


def cmd_draw(args) -> int:
    import time

    from tqdm.auto import tqdm

    from jaxdraw.draw import run as drawlib
    from jaxdraw.draw import checkpoints, files, output, scenes, tables
    from jaxdraw.engine.simulate import SimulationError
    from jaxdraw.engine.throughput import particle_steps_per_second

    t_start = time.perf_counter()
    out = Path(args.out)
    changes = {}
    if args.precision:
        changes["precision"] = args.precision
    if args.barrier_radius is not None:
        changes["barrier_radius"] = args.barrier_radius
    if args.max_draws is not None:
        changes["max_draws"] = args.max_draws
    checkpoint = out / checkpoints.CHECKPOINT
    resuming = args.resume and (checkpoint.exists() or (out / checkpoints.LEGACY_CHECKPOINT).exists())
    try:
        # Resuming without a checkpoint starts afresh, in a cleaned folder.
        files.prepare_folder(out, resuming)
        files.check_writable(out)
        if resuming:
            data = checkpoints.load_checkpoint(out)
            saved = data["setup"]
            if args.scene is not None and args.scene != saved.name:
                raise ValueError(f"{checkpoint} is from a different setup (scene {saved.name!r}, not "
                                 f"{args.scene!r}); run without --resume to start again")
            differ = [f"{k} ({getattr(saved, k)!r} in the checkpoint, {v!r} asked for)"
                      for k, v in changes.items() if k != "max_draws" and getattr(saved, k) != v]
            if differ:
                raise ValueError(f"{checkpoint} is from a different setup: {'; '.join(differ)}. A resumed draw "
                                 "may change only --max-draws; run without --resume to start again")
            setup = dataclasses.replace(saved, max_draws=changes.get("max_draws", saved.max_draws))
        else:
            setup = scenes.setup(args.scene or "quick", **changes)
    except (ValueError, OSError, checkpoints.CheckpointError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2

    bars = {}
    show = not args.no_progress
    stop = _Stop()

    def on_progress(info):
        if info["stage"] != "draw" and stop():
            raise _StoppedInStage(info["stage"])
        if not show:
            return
        rate = particle_steps_per_second(info["particle_steps"], info["run_seconds"])
        rate = "—" if rate is None else f"{rate:.3g}"
        if info["stage"] != "draw":
            bar = bars.get("prepare")
            if bar is None:
                bar = bars["prepare"] = tqdm(total=None, desc="prepare", unit="s sim", bar_format=(
                    "{desc}: {n:.2f} s simulated [{elapsed}] {postfix}"))
            bar.n = info["time"]
            bar.set_postfix_str(f"stage {info['stage']}, {rate} particle-steps/s")
            return
        if "prepare" in bars:
            bars.pop("prepare").close()
        bar = bars.get("draw")
        if bar is None:
            bar = bars["draw"] = tqdm(total=setup.max_draws * setup.draw_interval, desc="draw", unit="s sim",
                                      bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} s "
                                                 "[{elapsed}<{remaining} at most] {postfix}")
        bar.n = min(info["draw_time"], bar.total)
        bar.set_postfix_str(f"draw {info['draw']}, {info['accumulated_mass']:.1f} kg drawn, "
                            f"{rate} particle-steps/s")

    def close_bars():
        for bar in bars.values():
            bar.close()
        bars.clear()

    resume_line = f"resume with: jaxdraw draw --out {out} --resume"
    with stop, warnings.catch_warnings():
        # A warning (a stage that did not settle) is one line, when it happens.
        warnings.showwarning = lambda message, *a, **k: print(f"warning: {message}", file=sys.stderr)
        try:
            if resuming:
                run = drawlib.DrawRun.restore(data, on_progress=on_progress, max_draws=setup.max_draws)
                where = _where(run)
                extended = (f", max_draws {data['setup'].max_draws} -> {setup.max_draws}"
                            if setup.max_draws != data["setup"].max_draws else "")
                print(f"resuming {where} from {checkpoint}{extended}", file=sys.stderr)
                if run.stopped:
                    print(f"the draw has ended ({run.stopped}); writing its results", file=sys.stderr)
            else:
                run = drawlib.DrawRun(setup, on_progress=on_progress)
            wall_before = run.stage_seconds.get("wall", 0.0)

            def save():
                run.stage_seconds["wall"] = wall_before + time.perf_counter() - t_start
                checkpoints.save_checkpoint(run, out)

            stages = {"generated": run.generate_and_deposit, "deposited": run.trim, "trimmed": run.lay_barrier,
                      "barrier": run.settle, "settled": run.mark_layers}
            if not resuming:
                save()
            while run.stage in stages and not stop():
                stages[run.stage]()
                save()
            while not run.stopped and not stop():
                if run.draw(should_stop=stop) is not None:
                    tables.write_tables(run, out)
                save()
        except _StoppedInStage as err:
            close_bars()
            print(f"stopped during stage {err.args[0]!r}; the checkpoint holds the run before it "
                  f"(stage {run.stage!r}). {resume_line}", file=sys.stderr)
            return stop.exit_code
        except (SimulationError, drawlib.DrawError) as err:
            close_bars()
            print(f"draw stopped: {err}", file=sys.stderr)
            return 3
        close_bars()
        if stop():
            print(f"stopped {_where(run)}; checkpoint saved in {checkpoint}. {resume_line}", file=sys.stderr)
            return stop.exit_code
        summary = output.write_all(run, out, gif=not args.no_gif, vtk=args.vtk,
                                   extra={"wall_seconds": wall_before + time.perf_counter() - t_start})
        save()
    wall = run.stage_seconds["wall"]
    cmp = summary["paper"]
    top = (f"column at the top after draw {cmp['top_draw']} ({cmp['top_mass']:.1f} kg)" if cmp["top_draw"]
           else "column did not reach the top")
    print(f"{len(run.records)} draws, {cmp['total_mass']:.1f} kg drawn, {top}; {run.stopped}. "
          f"{summary['steps']} steps, {summary['precision']}, {wall:.0f} s -> {out}")
    return 0


def cmd_convert_checkpoint(args) -> int:
    import pickle

    from jaxdraw.draw import checkpoints

    try:
        path = checkpoints.convert_legacy(Path(args.out))
    except (OSError, checkpoints.CheckpointError, pickle.UnpicklingError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"converted {Path(args.out) / checkpoints.LEGACY_CHECKPOINT} -> {path} (the pickle is left in place)")
    return 0


CACHE_HELP = ("do not use the persistent compilation cache ($JAXDRAW_CACHE_DIR, else ~/.cache/jaxdraw/xla), "
              "which lets a second run of a scene of the same shapes start in about a second")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jaxdraw", description="Differentiable 2D DEM for ore draw.")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("simulate", help="run a scene file")
    p.add_argument("scene", help="scene file (TOML)")
    p.add_argument("--out", required=True, help="output folder (replaced when the run succeeds)")
    p.add_argument("--precision", choices=("float32", "float64"), help="override the scene's precision")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-cache", action="store_true", help=CACHE_HELP)
    p.add_argument("--resume", action="store_true",
                   help="continue from DIR's checkpoint (written every --checkpoint-every s and on Ctrl-C)")
    p.add_argument("--checkpoint-every", type=float, default=300.0, metavar="SECONDS",
                   help="wall-clock seconds between checkpoints (default 300; 0: only when stopped)")
    p.add_argument("--vtk", action="store_true",
                   help="also write DIR/vtk/: a .vtu per part and frame and run.pvd, for ParaView "
                        "(disks, walls, bonds, force chains; records contact forces)")
    p.add_argument("--contacts", action="store_true",
                   help="record each frame's contact forces and wall reactions in trajectory.npz")
    p.add_argument("--plot-history", action="store_true",
                   help="plot the scene's [[history]] entries into DIR/history.png")
    p.set_defaults(func=cmd_simulate)
    d = sub.add_parser("draw", help="the paper's single-drawpoint draw under a flexible barrier")
    d.add_argument("--scene", choices=("quick", "paper"),
                   help="quick: a reduced study of about a minute (default); paper: the paper's model (hours); "
                        "with --resume, the checkpoint's")
    d.add_argument("--out", default="results/draw", help="results folder (default results/draw)")
    d.add_argument("--resume", action="store_true",
                   help="continue from the folder's checkpoint (also a finished draw, with a larger --max-draws)")
    d.add_argument("--precision", choices=("float32", "float64"), help="override the scene's precision")
    d.add_argument("--barrier-radius", type=float, help="barrier disk radius [m] (Table 3 prints 0.0015)")
    d.add_argument("--max-draws", type=int, help="end after this many draws at the latest")
    d.add_argument("--no-progress", action="store_true", help="no progress bar")
    d.add_argument("--no-gif", action="store_true", help="skip the animation")
    d.add_argument("--vtk", action="store_true",
                   help="also write DIR/vtk/: each snapshot as .vtu files and run.pvd, for ParaView")
    d.add_argument("--no-cache", action="store_true", help=CACHE_HELP)
    d.set_defaults(func=cmd_draw)
    c = sub.add_parser("convert-checkpoint",
                       help="convert a draw folder's legacy pickle checkpoint (runs the pickle: only your own)")
    c.add_argument("out", help="the draw's results folder")
    c.set_defaults(func=cmd_convert_checkpoint, no_cache=True)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from jaxdraw.engine import compile_cache

    compile_cache.disable() if args.no_cache else compile_cache.enable()
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
