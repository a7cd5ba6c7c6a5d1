#!/usr/bin/env bash
# Throughput of railjax sweeps on an NVIDIA GPU: install railjax with a CUDA JAX into a venv (or
# use an interpreter whose JAX already sees the GPU), record the card and the GPU's own float64
# matmul rate, and run benchmarks/throughput.py --json at GPU-sized batches (10^4-10^5 tracks).
#
#   bash benchmarks/gpu.sh [DIR]    # results in DIR, else $OUT, else benchmarks/gpu-results/
#
# Environment (defaults in brackets):
#   SEEDS            batch sizes, one throughput run each, chunk = batch ["16384 65536"]
#   LENGTH_M         evaluated length per track [300]; the lead-in is throughput.py's 100 m
#   REPEATS          timed repeats per variant [3]
#   EXTRA_ARGS       more throughput.py options ["--reference-seeds 1 --reference-length-m 100
#                    --scipy-length-m 20"]: Dopri8 and scipy run one track at a time, slowly
#   PYTHON           an interpreter with a CUDA JAX to use as it is (railjax from this tree on
#                    PYTHONPATH, nothing installed: for machines without network access)
#   VENV             the venv to make or reuse otherwise [benchmarks/.venv-gpu]
#   JAX_VERSION      JAX installed into the venv [0.10.2, the version of the CPU figures]
#   CUDA_EXTRA       jax extra, cuda12 or cuda13 [cuda13 if the driver offers CUDA >= 13]
#   ALLOW_CPU=1      run without a GPU (to try the script itself at tiny sizes)
# Running it again reuses the venv (installing only if its JAX sees no GPU) and overwrites the
# files in DIR: card.csv, gpu_matmul.json, throughput_<seeds>.json and .log, environment.txt.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
out=${1:-${OUT:-$root/benchmarks/gpu-results}}
seeds=${SEEDS:-16384 65536}
length_m=${LENGTH_M:-300}
repeats=${REPEATS:-3}
extra_args=${EXTRA_ARGS:---reference-seeds 1 --reference-length-m 100 --scipy-length-m 20}
jax_version=${JAX_VERSION:-0.10.2}
allow_cpu=${ALLOW_CPU:-0}
mkdir -p "$out"

say() { printf 'gpu.sh: %s\n' "$*" >&2; }

# Whether interpreter $1 imports JAX with a GPU backend (or any backend under ALLOW_CPU=1).
sees_gpu() {
    "$1" - "$allow_cpu" <<'PY' 2>/dev/null
import sys
import jax
sys.exit(0 if jax.default_backend() == "gpu" or sys.argv[1] == "1" else 1)
PY
}

if command -v nvidia-smi >/dev/null; then
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv >"$out/card.csv"
    cuda_major=$(nvidia-smi | sed -n 's/.*CUDA Version: *\([0-9][0-9]*\).*/\1/p' | head -n 1)
elif [[ $allow_cpu == 1 ]]; then
    printf 'name, memory.total [MiB], driver_version\nnone (ALLOW_CPU=1), -, -\n' >"$out/card.csv"
    cuda_major=0
else
    say "nvidia-smi not found: no NVIDIA GPU here (ALLOW_CPU=1 runs the script anyway)"
    exit 1
fi
say "card: $(tail -n +2 "$out/card.csv")"

if [[ -n ${PYTHON:-} ]]; then
    py=$PYTHON
    sees_gpu "$py" || { say "$py: its JAX sees no GPU"; exit 1; }
    export PYTHONPATH="$root${PYTHONPATH:+:$PYTHONPATH}"
else
    venv=${VENV:-$root/benchmarks/.venv-gpu}
    py=$venv/bin/python
    [[ -x $py ]] || python3 -m venv "$venv"
    if ! sees_gpu "$py"; then
        extra=${CUDA_EXTRA:-$([[ ${cuda_major:-0} -ge 13 ]] && echo cuda13 || echo cuda12)}
        say "installing railjax, scipy and jax[$extra]==$jax_version into $venv"
        "$py" -m pip install -q --upgrade pip
        "$py" -m pip install -q -e "$root" scipy "jax[$extra]==$jax_version"
        sees_gpu "$py" || { say "jax[$extra] installed, but JAX sees no GPU"; exit 1; }
    fi
fi

"$py" - >"$out/environment.txt" <<'PY'
import platform
import jax
print("python", platform.python_version())
print("jax", jax.__version__, "backend", jax.default_backend())
print("devices", jax.devices())
PY

# The card's own float64 matmul rate: throughput.py's peak_fraction is against numpy on the host.
"$py" - "$allow_cpu" >"$out/gpu_matmul.json" <<'PY'
import json, sys, time
import jax
import jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
n = 512 if sys.argv[1] == "1" else 8192
a = jax.random.normal(jax.random.key(0), (n, n), jnp.float64)
f = jax.jit(lambda x: x @ x)
f(a).block_until_ready()
best = float("inf")
for _ in range(5):
    t0 = time.perf_counter()
    f(a).block_until_ready()
    best = min(best, time.perf_counter() - t0)
print(json.dumps({"n": n, "fp64_matmul_gflops": 2 * n**3 / best / 1e9,
                  "device": str(jax.devices()[0])}))
PY
say "float64 matmul: $(cat "$out/gpu_matmul.json")"

for n in $seeds; do
    say "throughput.py --seeds $n --chunk-size $n (log in $out/throughput_$n.log)"
    # shellcheck disable=SC2086  # EXTRA_ARGS is a list of options
    "$py" "$root/benchmarks/throughput.py" --json --seeds "$n" --chunk-size "$n" \
        --length-m "$length_m" --repeats "$repeats" $extra_args \
        >"$out/throughput_$n.json" 2>"$out/throughput_$n.log" ||
        { say "throughput.py failed: $(tail -n 1 "$out/throughput_$n.log")"; exit 1; }
    say "$(head -c 400 "$out/throughput_$n.json")"
done
say "done: $out"
