"""Start-up without JAX: reading a scene and the calibration package import no JAX.

Importing JAX takes seconds; a misspelt key or ``--help`` must answer at once.
Each check runs in a fresh interpreter, where nothing has imported JAX yet.
"""

import os
import subprocess
import sys

import pytest


def _imports_jax(code: str) -> bool:
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys\nprint('jax' in sys.modules)"],
                         capture_output=True, text=True, check=True)
    return out.stdout.strip().splitlines()[-1] == "True"


@pytest.mark.parametrize("module", ["jaxdraw.engine.scenefile", "jaxdraw.engine.scene", "jaxdraw.draw.paper",
                                    "calibration"])
def test_module_needs_no_jax(module):
    assert not _imports_jax(f"import {module}")


def test_a_scene_is_read_and_checked_without_jax(tmp_path):
    scene = tmp_path / "scene.toml"
    scene.write_text("[simulation]\nduration = 0.1\ndt = 1e-4\n\n[materials.ore]\nkn = 1e6\nks = 1e6\n"
                     "density = 2600.0\n\n[[particles]]\nmaterial = 'ore'\nposition = [[0.0, 0.0]]\n"
                     "radius = [0.01]\n")
    assert not _imports_jax(f"from jaxdraw.engine.scenefile import load_scene\nload_scene({str(scene)!r})")


def test_engine_and_calibration_still_turn_on_64_bit_mode():
    for first in ("import jaxdraw.engine", "import calibration", "import jax\nimport jaxdraw.engine"):
        code = first + "\nimport jax.numpy as jnp\nprint(jnp.zeros(1, jnp.float64).dtype)"
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        assert out.stdout.strip() == "float64", first


def test_calibration_names_load_when_used():
    code = "import calibration\nprint(calibration.fit.__module__, calibration.LMConfig.__name__)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["calibration.lm", "LMConfig"]
    bad = subprocess.run([sys.executable, "-c", "import calibration\ncalibration.no_such_name"],
                         capture_output=True, text=True)
    assert bad.returncode != 0 and "no_such_name" in bad.stderr


@pytest.mark.parametrize("command", [
    "from calibration.cli import main\nmain(['--help'])",
    "from calibration.cli import main\nmain(['draw', '--help'])",
    "from calibration.cli import main\nmain(['stochastic-medium', '--residual', 'nope'])",
    "from jaxdraw.cli import main\nmain(['--help'])",
    "from jaxdraw.cli import main\nmain(['draw', '--help'])",
])
def test_help_and_usage_errors_import_no_jax(command):
    code = ("import contextlib, io\nwith contextlib.redirect_stdout(io.StringIO()), "
            "contextlib.redirect_stderr(io.StringIO()), contextlib.suppress(SystemExit):\n    "
            + command.replace("\n", "\n    "))
    assert not _imports_jax(code)


def test_the_command_lines_choices_are_the_libraries():
    from calibration import bond_modulus, cli, results, stochastic_medium
    from jaxdraw.draw import scenes

    assert cli.RESIDUALS == stochastic_medium.RESIDUALS
    assert cli.SIDES == results.SIDES
    assert cli.OBJECTIVES == bond_modulus.OBJECTIVES
    assert cli.SWEEP_POINTS == bond_modulus.SWEEP_POINTS
    assert sorted(cli.SCENES) == sorted(scenes.SETUPS)


def test_a_misspelt_scene_key_is_reported_without_jax(tmp_path):
    scene = tmp_path / "scene.toml"
    scene.write_text("[simulation]\ngravty = [0.0, 0.0]\n")
    code = (f"import sys\nfrom jaxdraw.cli import main\nassert main(['simulate', {str(scene)!r}, '--out', "
            f"{str(tmp_path / 'out')!r}]) == 2")
    out = subprocess.run([sys.executable, "-c", code + "\nprint('jax' in sys.modules)"], capture_output=True,
                         text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
    assert "simulation.gravty: unknown key; did you mean gravity?" in out.stderr


@pytest.mark.parametrize("jax_first", [False, True])
def test_the_compile_cache_is_on_whether_or_not_jax_was_imported(tmp_path, jax_first):
    """In the process that turns it on, and in a process that one starts (a pool's worker, a notebook's kernel)."""
    show = ("import jax\nprint(jax.config.jax_compilation_cache_dir, jax.config.jax_persistent_cache_min_compile_time_secs,"
            " jax.config.jax_persistent_cache_min_entry_size_bytes)")
    code = ("import jax\n" if jax_first else "") + (
        f"from jaxdraw.engine import compile_cache\ncompile_cache.enable({str(tmp_path)!r})\n{show}\n"
        f"import subprocess, sys\nsubprocess.run([sys.executable, '-c', {show!r}], check=True)")
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}  # not the suite's own cache
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert out.stdout.split() == [str(tmp_path), "0.0", "0"] * 2


@pytest.mark.parametrize("jax_first", [False, True])
def test_the_compile_cache_turned_off_stays_off_in_children_too(tmp_path, jax_first):
    """disable() (--no-cache) after a parent or this process turned the cache on: off here and in a child."""
    show = "import jax\nprint(jax.config.jax_compilation_cache_dir)"
    code = ("import jax\n" if jax_first else "") + (
        f"from jaxdraw.engine import compile_cache\ncompile_cache.enable({str(tmp_path)!r})\ncompile_cache.disable()\n"
        f"{show}\nimport subprocess, sys\nsubprocess.run([sys.executable, '-c', {show!r}], check=True)")
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(tmp_path / "a-parent-s"))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert out.stdout.split() == ["None", "None"]


def test_the_compile_cache_moves_and_stops_after_this_process_has_compiled(tmp_path):
    """JAX opens its cache at the first compile: a later disable() or enable(elsewhere) still holds."""
    a, b = tmp_path / "a", tmp_path / "b"
    code = (f"import jax, jax.numpy as jnp, os\nfrom jaxdraw.engine import compile_cache\n"
            f"count = lambda p: len(os.listdir(p)) if os.path.isdir(p) else 0\n"
            f"compile_cache.enable({str(a)!r})\njax.jit(lambda x: x + 1)(jnp.ones(3))\nfirst = count({str(a)!r})\n"
            f"compile_cache.disable()\njax.jit(lambda x: x * 3)(jnp.ones(3))\noff = count({str(a)!r})\n"
            f"compile_cache.enable({str(b)!r})\njax.jit(lambda x: x - 5)(jnp.ones(3))\n"
            f"print(first, off, count({str(a)!r}), count({str(b)!r}))")
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    first, off, later, moved = (int(v) for v in out.stdout.split())
    assert first > 0 and off == first and later == first and moved > 0
