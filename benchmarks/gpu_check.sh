#!/bin/sh
# The GPU path in one call, for a session that is lent a GPU machine:
#
#     sh benchmarks/gpu_check.sh            # on the GPU machine, from the repository's root
#     PYTHON=/path/to/venv/bin/python sh benchmarks/gpu_check.sh --dry-run   # here, on the CPU, 200 steps
#
# It needs only what that machine's image holds (JAX with CUDA, numpy, scipy,
# matplotlib, optax, tqdm, pytest): the checkout is put on PYTHONPATH, nothing
# is installed. Results go to $OUT (the device tool's folder), else
# out/gpu_check:
#   devices.txt        the backend and devices JAX sees
#   compensated.txt    the tests that fail if the compiler undoes the
#                      Kahan-compensated sums of float32 runs (a fused
#                      multiply-add or a reassociation in x + v dt): the
#                      float32 clock over 1e6 steps and the stiff chain's
#                      sag of ~5e-9 m against float64
#   sweep_float32.md   box2d's size sweep (2k-120k disks), jaxdraw only
#   float64.md         the 7,332-disk scene once in float64
# Every step runs even if one before it failed; the exit status is the
# number of steps that failed.
set -u
steps=20000
sweep="--sweep"
if [ "${1:-}" = "--dry-run" ]; then
    steps=200
    sweep="--scales 0.5 1"
fi
out=${OUT:-out/gpu_check}
mkdir -p "$out"
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1 TQDM_DISABLE=1
export JAXDRAW_CACHE_DIR="${JAXDRAW_CACHE_DIR:-/tmp/jaxdraw-gpu-cache}"
py=${PYTHON:-python3}
failed=0
"$py" -c 'import jax; print(jax.__version__, jax.default_backend(), jax.devices())' >"$out/devices.txt" 2>&1 \
    || failed=$((failed + 1))
cat "$out/devices.txt"
"$py" -m pytest -q -p no:cacheprovider \
    tests/test_integrate.py::test_compensated_clock_keeps_float32_time \
    tests/test_stability.py::test_float32_resolves_a_stiff_chain_sag \
    tests/test_stability.py::test_float32_clock_keeps_time_over_a_million_steps \
    >"$out/compensated.txt" 2>&1 || failed=$((failed + 1))
tail -n 3 "$out/compensated.txt"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# shellcheck disable=SC2086
"$py" benchmarks/box2d.py $sweep --steps "$steps" --skip-lammps --precision float32 --out "$work/sweep" \
    >"$work/sweep.log" 2>&1 || failed=$((failed + 1))
cp "$work/sweep/sweep.md" "$out/sweep_float32.md" 2>/dev/null || tail -n 20 "$work/sweep.log" >"$out/sweep_float32.md"
"$py" benchmarks/box2d.py --steps "$steps" --skip-lammps --precision float64 --out "$work/f64" \
    >"$work/f64.log" 2>&1 || failed=$((failed + 1))
cp "$work/f64/benchmark.md" "$out/float64.md" 2>/dev/null || tail -n 20 "$work/f64.log" >"$out/float64.md"
cat "$out/sweep_float32.md" "$out/float64.md"
echo "gpu_check: $failed step(s) failed; results in $out"
exit "$failed"
