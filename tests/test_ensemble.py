"""Ensembles of draws: the local pool, the cache, failed members, the Dask path, the command line.

The members are tiny draws of one draw each (a 0.24 m model, ~200 disks);
the first compile dominates, and the suite's compilation cache (conftest)
serves the rest.
"""

import math
import os
from pathlib import Path

import pytest
from conftest import strict_json

from calibration import cli, ensemble, executors
from calibration.ensemble import Member, MemberError
from conftest import tiny_setup as shared_tiny_setup
from jaxdraw.draw import scenes

# One worker builds this module's module-scoped fixtures (pyproject's --dist loadgroup).
pytestmark = pytest.mark.xdist_group("ensemble")


def tiny_setup(**changes):
    """The suite's tiny draw, one draw long."""
    return shared_tiny_setup(**{"max_draws": 1, **changes})


GOOD = [Member(tiny_setup(), {}, 0), Member(tiny_setup(), {}, 1), Member(tiny_setup(), {"bond_modulus": 2e5}, 0)]
REJECTED = Member(tiny_setup(), {"friction_oops": 1}, 0)
# Passes DrawSetup's checks, but the band of stage 1 is too thin for a disk: the draw raises.
BROKEN = Member(tiny_setup(generation_bottom=0.135, generation_top=0.14), {}, 0)


@pytest.fixture(scope="module")
def pool(tmp_path_factory):
    out = tmp_path_factory.mktemp("ensemble") / "out"
    events = []
    records = ensemble.run_ensemble(GOOD + [REJECTED, BROKEN], out, workers=2, on_progress=events.append)
    return out, records, events


def _finite(v):
    return isinstance(v, (int, float)) and math.isfinite(v)


# ---------------------------------------------------------------- members, keys


def test_member_setup_refuses_in_words():
    cases = [({"friction_oops": 1}, "not a field of DrawSetup"),
             ({"precision": 1}, "not a number the setup takes"),
             ({"seed": 3}, "the member's own seed"),
             ({"bond_modulus": "1e7"}, "must be a number"),
             ({"bond_modulus": True}, "must be a number"),
             ({"bond_modulus": math.nan}, "must be a number"),
             ({"max_draws": 1.5}, "whole number"),
             ({"fill_mass": -1.0}, "fill_mass must be a positive number")]
    for changes, words in cases:
        with pytest.raises(MemberError, match=words):
            ensemble.member_setup(Member("quick", changes))
    with pytest.raises(MemberError, match="unknown scene 'nope'"):
        ensemble.member_setup(Member("nope"))
    with pytest.raises(MemberError, match="seed must be a non-negative integer"):
        ensemble.member_setup(Member("quick", {}, -1))


def test_member_setup_applies_changes_and_seed():
    s = ensemble.member_setup(Member("quick", {"bond_modulus": 2e7, "max_draws": 3.0}, 5))
    assert s == scenes.quick_setup(bond_modulus=2e7, max_draws=3, seed=5)
    assert isinstance(s.max_draws, int)
    s = ensemble.member_setup(Member(tiny_setup(), {"fill_mass": 1}, 2))
    assert s == tiny_setup(fill_mass=1.0, seed=2) and isinstance(s.fill_mass, float)


def test_member_key_is_the_setup_the_seed_and_the_code():
    key = ensemble.member_key(Member("quick", {"max_draws": 2}, 0))
    assert key == ensemble.member_key(Member(scenes.quick_setup(max_draws=2)))  # same fields, same key
    assert key == ensemble.member_key(Member("quick", {"max_draws": 2.0}, 0))
    assert key != ensemble.member_key(Member("quick", {"max_draws": 2}, 1))
    assert key != ensemble.member_key(Member("quick", {"max_draws": 3}, 0))
    assert key != ensemble.member_key(Member("paper", {"max_draws": 2}, 0))
    assert len(ensemble.code_version()) == 16 and int(ensemble.code_version(), 16) >= 0


def test_members_are_hashable_and_order_their_changes():
    a = Member("quick", {"bond_modulus": 1e7, "fill_mass": 2.0}, 1)
    b = Member("quick", {"fill_mass": 2.0, "bond_modulus": 1e7}, 1)
    assert a == b and hash(a) == hash(b) and a.params() == {"bond_modulus": 1e7, "fill_mass": 2.0}


def test_grid_is_every_combination_then_the_seeds():
    members = ensemble.grid("quick", {"bond_modulus": [1e7, 2e7], "fill_mass": [1.0, 2.0, 3.0]}, [0, 1])
    assert len(members) == 12
    assert members[0] == Member("quick", {"bond_modulus": 1e7, "fill_mass": 1.0}, 0)
    assert members[1] == Member("quick", {"bond_modulus": 1e7, "fill_mass": 1.0}, 1)
    assert members[-1] == Member("quick", {"bond_modulus": 2e7, "fill_mass": 3.0}, 1)
    assert len(set(members)) == 12
    assert ensemble.grid("quick", {}, [0, 3]) == [Member("quick", {}, 0), Member("quick", {}, 3)]


def test_an_out_folder_with_other_files_is_refused(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="notes.txt"):
        ensemble.run_ensemble(GOOD, tmp_path, workers=1)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]
    assert (tmp_path / "notes.txt").read_text() == "mine"


# ---------------------------------------------------------------- the local pool


def test_the_pool_runs_members_with_finite_results(pool):
    out, records, _ = pool
    assert [r["status"] for r in records[:3]] == ["done"] * 3
    folders = {r["folder"] for r in records[:3]}
    assert len(folders) == 3
    for member, r in zip(GOOD, records):
        saved = strict_json((Path(r["folder"]) / ensemble.MEMBER_FILE).read_text())
        assert saved["key"] == ensemble.member_key(member) and saved["status"] == "done"
        assert saved["seed"] == member.seed and saved["changes"] == member.params()
        res = saved["results"]
        assert res["draws"] == 1 and _finite(res["total_mass"]) and res["total_mass"] > 0
        assert [row["draw"] for row in res["table_6"]] == [1]
        assert all(_finite(row["accumulated_mass"]) and _finite(row["column_height"]) for row in res["table_6"])
        assert _finite(saved["wall_seconds"]) and saved["error"] is None
        assert (Path(r["folder"]) / "draws.csv").exists() and not (Path(r["folder"]) / "figures").exists()
    summary = strict_json((out / ensemble.ENSEMBLE_FILE).read_text())
    assert [m["status"] for m in summary["members"]] == ["done"] * 3 + ["rejected", "failed"]


def test_failed_members_are_reported_while_the_others_finish(pool):
    _, records, _ = pool
    rejected, failed = records[3], records[4]
    assert rejected["status"] == "rejected" and rejected["changes"] == {"friction_oops": 1}
    assert "friction_oops" in rejected["error"] and rejected["folder"] is None
    assert failed["status"] == "failed" and failed["seed"] == 0 and failed["results"] is None
    assert failed["error"].startswith("PackingError: ") and "too small" in failed["error"]
    saved = strict_json((Path(failed["folder"]) / ensemble.MEMBER_FILE).read_text())
    assert saved["status"] == "failed" and saved["error"] == failed["error"] and "Traceback" in saved["traceback"]


def test_progress_counts_members(pool):
    _, _, events = pool
    first, last = events[0], events[-1]
    assert first["last"] is None and first["done"] == 0 and first["failed"] == 1  # the rejected one
    assert first["seconds_left"] is None and first["running"] == 2
    assert len(events) == 1 + 4
    assert (last["total"], last["done"], last["failed"], last["running"], last["waiting"]) == (5, 3, 2, 0, 0)
    assert last["seconds_left"] == 0.0
    assert all(a["done"] + a["failed"] <= b["done"] + b["failed"] for a, b in zip(events, events[1:]))
    assert all(e["seconds_left"] is None or e["seconds_left"] >= 0 for e in events)


def test_a_rerun_runs_no_finished_member(pool):
    out, records, _ = pool
    stamps = {r["folder"]: (Path(r["folder"]) / ensemble.MEMBER_FILE).stat().st_mtime_ns for r in records[:3]}
    again = ensemble.run_ensemble(GOOD + GOOD[:1], out, workers=2)
    assert [r["status"] for r in again] == ["cached"] * 4
    assert [r["results"] for r in again[:3]] == [r["results"] for r in records[:3]]
    assert {r["folder"]: (Path(r["folder"]) / ensemble.MEMBER_FILE).stat().st_mtime_ns for r in again[:3]} == stamps


# ---------------------------------------------------------------- a pool kept across ensembles


def _pids(pool, jobs):
    got, workers = {}, []
    pool.run(os.getpid, {i: () for i in range(jobs)}, lambda i, r, e: got.__setitem__(i, (r, e)), workers.append)
    assert sorted(got) == list(range(jobs)) and all(e is None for _, e in got.values())
    return {r for r, _ in got.values()}, workers


def test_a_local_pool_keeps_its_processes_across_runs():
    with executors.LocalPool(2) as pool:
        (first, n1), (second, n2) = _pids(pool, 6), _pids(pool, 1)
    assert n1 == [2] and n2 == [1]  # started() is told the processes the jobs can use
    assert os.getpid() not in first
    assert len(first | second) <= 2  # no third process: the second run used the first one's
    # A closed pool starts anew when given jobs again.
    pool2 = executors.LocalPool(1)
    again, _ = _pids(pool2, 1)
    pool2.close()
    assert again.isdisjoint(first | second)


def test_a_pool_whose_process_dies_fails_its_jobs_and_recovers():
    errors = {}
    with executors.LocalPool(1) as pool:
        pool.run(os._exit, {0: (3,)}, lambda i, r, e: errors.__setitem__(i, e), lambda n: None)
        after, _ = _pids(pool, 2)
    assert type(errors[0]).__name__ == "BrokenProcessPool"
    assert len(after) == 1


def test_a_pool_excludes_workers_and_scheduler(tmp_path):
    with pytest.raises(ValueError, match="one of the three"):
        ensemble.run_ensemble(GOOD[:1], tmp_path, workers=1, pool=executors.LocalPool(1))
    with pytest.raises(ValueError, match="positive integer"):
        executors.LocalPool(0)


# ---------------------------------------------------------------- Dask


def test_dask_gives_the_pool_s_results(pool, tmp_path):
    from distributed import LocalCluster

    _, records, _ = pool
    with LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None) as cluster:
        events = []
        dask = ensemble.run_ensemble(GOOD + [BROKEN], tmp_path, scheduler=cluster.scheduler_address,
                                     on_progress=events.append)
    assert [r["status"] for r in dask] == ["done"] * 3 + ["failed"]
    assert events[0]["running"] == 2 and events[-1]["done"] == 3
    for here, there in zip(records[:3], dask):
        assert there["key"] == here["key"]
        assert there["results"] == here["results"]
        for name in ("draws.csv", "drawn.csv", "particles.csv", "barrier_profile.csv"):
            assert (Path(there["folder"]) / name).read_bytes() == (Path(here["folder"]) / name).read_bytes(), name


# ---------------------------------------------------------------- the command line


@pytest.mark.parametrize("argv,words", [
    (["--set", "bond_modulus"], "--set takes NAME=V1,V2"),
    (["--set", "bond_modulus=1e7,abc"], "'abc' is not a number"),
    (["--seeds", "0,x"], "--seeds takes non-negative integers"),
    (["--workers", "0"], "--workers must be a positive integer"),
    (["--workers", "2", "--scheduler", "tcp://localhost:1"], "not allowed with argument"),
])
def test_cli_usage_errors(capsys, tmp_path, argv, words):
    assert cli.main(["ensemble", "--out", str(tmp_path / "out")] + argv) == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("argv,words", [
    (["--set", "oops=1,2"], "cannot change 'oops': not a field of DrawSetup"),
    (["--set", "max_draws=1.5"], "max_draws must be a whole number"),
    (["--set", "fill_mass=1", "--set", "fill_mass=2"], "--set fill_mass is given twice"),
])
def test_cli_refuses_members_before_anything_runs(capsys, tmp_path, argv, words):
    assert cli.main(["ensemble", "--out", str(tmp_path / "out")] + argv) == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_cli_refuses_a_folder_of_other_files(capsys, tmp_path):
    (tmp_path / "keep.csv").write_text("1,2\n")
    assert cli.main(["ensemble", "--set", "max_draws=1", "--out", str(tmp_path)]) == 2
    assert "keep.csv" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.csv"]


def test_cli_set_values_make_the_product_of_members(capsys, monkeypatch, tmp_path):
    seen = {}

    def run(members, out, **kw):
        seen.update(members=members, out=out, **kw)
        out.mkdir()
        (out / ensemble.ENSEMBLE_FILE).write_text('{"members": []}')
        return [dict(scene="quick", changes=m.params(), seed=m.seed, status="cached", error=None, wall_seconds=1.0,
                     results=None, folder=str(out / f"member-{i:016x}")) for i, m in enumerate(members)]

    monkeypatch.setattr(ensemble, "run_ensemble", run)
    argv = ["ensemble", "--set", "bond_modulus=1e7,2e7", "--set", "max_draws=2", "--seeds", "0,1",
            "--workers", "3", "--out", str(tmp_path / "o")]
    assert cli.main(argv) == 0
    assert seen["members"] == ensemble.grid("quick", {"bond_modulus": [1e7, 2e7], "max_draws": [2]}, [0, 1])
    assert seen["workers"] == 3 and seen["scheduler"] is None and seen["cache"] and not seen["figures"]
    table = capsys.readouterr().out.splitlines()
    assert table[0].split()[:5] == ["member", "status", "seed", "bond_modulus", "max_draws"]
    assert len(table) == 5 and table[1].split()[:5] == ["member-0000000000000000", "cached", "0", "1e+07", "2"]
    assert cli.main(argv[:-2] + ["--out", str(tmp_path / "p"), "--json"]) == 0
    assert strict_json(capsys.readouterr().out) == {"members": []}


def test_cli_runs_an_ensemble_and_reruns_none(capsys, monkeypatch, tmp_path):
    monkeypatch.setitem(scenes.SETUPS, "tiny", tiny_setup)  # resolved here; the workers get the setup
    monkeypatch.setattr(cli, "SCENES", (*cli.SCENES, "tiny"))  # the parser's choices (written in cli)
    argv = ["ensemble", "--scene", "tiny", "--set", "bond_modulus=3e5", "--seeds", "0", "--workers", "1",
            "--out", str(tmp_path)]
    assert cli.main(argv) == 0
    captured = capsys.readouterr()
    assert "ensemble: 0/1 done (0 cached), 1 running, 0 failed" in captured.err
    assert "ensemble: 1/1 done (0 cached), 0 running, 0 failed" in captured.err
    assert "  done: seed 0 bond_modulus=300000 (1 draws" in captured.err
    assert captured.out.splitlines()[1].split()[1:4] == ["done", "0", "3e+05"]
    assert cli.main(argv + ["--json"]) == 0
    summary = strict_json(capsys.readouterr().out)
    assert [m["status"] for m in summary["members"]] == ["cached"]
    assert summary["members"][0]["key"] == ensemble.member_key(Member(tiny_setup(), {"bond_modulus": 3e5}, 0))


def test_cli_ctrl_c_says_how_to_go_on(capsys, monkeypatch, tmp_path):
    def stopped(*args, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(ensemble, "run_ensemble", stopped)
    assert cli.main(["ensemble", "--set", "max_draws=1", "--out", str(tmp_path)]) == 130
    assert "the same command goes on from there" in capsys.readouterr().err
