"""The persistent compilation cache: wall time of the same command run twice in a fresh cache.

Each command runs as a new process (as a user runs it), first with an empty cache directory, then
again with the cache the first run filled, and once more with ``--no-cache`` as the baseline.
Prints the wall times, the ratio second/first and the size of the cache.

    python benchmarks/compile_cache.py [--json] [--paper]

``--paper`` adds ``railjax paper --out DIR --seeds 2 --length-m 200`` (minutes on two cores).
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SIMULATE = ["simulate", "--speed-kmh", "200", "--seeds", "4", "--length-m", "200", "--json"]
TINY = ["modes", "--speed-kmh", "200", "--json"]  # the test suite's check that the script runs
PAPER = ["paper", "--seeds", "2", "--length-m", "200", "--no-identified"]


def run(args, env) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "railjax", *args], env=env, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    return time.perf_counter() - t0


def measure(name, args, tmp: Path) -> dict:
    cache = tmp / f"cache-{name}"
    env = {**os.environ, "RAILJAX_CACHE_DIR": str(cache)}
    env.pop("RAILJAX_NO_CACHE", None)
    out = []
    for k in range(2):
        extra = ["--out", str(tmp / f"{name}-{k}")] if name == "paper" else []
        out.append(run([*args, *extra], env))
    extra = ["--out", str(tmp / f"{name}-nocache")] if name == "paper" else []
    baseline = run([*args, *extra, "--no-cache"], env)
    size = sum(f.stat().st_size for f in cache.rglob("*") if f.is_file())
    return {"first_s": out[0], "second_s": out[1], "no_cache_s": baseline,
            "second_over_first": out[1] / out[0], "cache_mb": size / 1e6,
            "command": "railjax " + " ".join(args)}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--paper", action="store_true")
    ap.add_argument("--tiny", action="store_true", help="railjax modes instead of simulate")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        res = {"simulate": measure("simulate", TINY if a.tiny else SIMULATE, Path(d))}
        if a.paper:
            res["paper"] = measure("paper", PAPER, Path(d))
    res["machine"] = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"
    if a.json:
        print(json.dumps(res))
        return
    for k, r in res.items():
        if k == "machine":
            continue
        print(f"{r['command']}: first {r['first_s']:.1f} s, second {r['second_s']:.1f} s "
              f"({r['second_over_first']:.2f}x), --no-cache {r['no_cache_s']:.1f} s, "
              f"cache {r['cache_mb']:.1f} MB")  # fmt: skip
    print(res["machine"])


if __name__ == "__main__":
    main()
