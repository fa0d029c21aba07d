"""`phongfit.explain` timed, cold and warm, for two copies of phongfit side by side: the
built-in ShadedCylinder (256²) against the float targets of data_synthetic/shaded_cylinder/.
Each run is a fresh process (no persistent compilation cache): its first explain compiles the
candidates' program (and the pairs' where a target needs them), the later ones re-use them.
The copies alternate, run by run, so that a load on the machine falls on both alike.

    python benchmarks/explain_timing.py [--runs N] [--json] SRC [SRC ...]

Each SRC is a copy's src/ folder (its `phongfit` package), put first on the child's PYTHONPATH.
It prints, per copy, each run's cold call (the first target) and its warm calls (every target,
the first again included), then the medians; and each target's answer, which the copies should
share.
"""

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
TARGETS = sorted((ROOT / "data_synthetic" / "shaded_cylinder").glob("*.exr"))

# The child: one cold explain, then every target warm, as JSON on its last line.
CHILD = """
import json, sys, time
start = time.perf_counter()
import phongfit
imported = time.perf_counter() - start
scene = phongfit.default_scene()
targets = sys.argv[1:]
times, answers = {}, {}
start = time.perf_counter()
phongfit.explain(scene, targets[0])
cold = time.perf_counter() - start
for path in targets:
    start = time.perf_counter()
    best = phongfit.explain(scene, path)[0]
    times[path] = time.perf_counter() - start
    answers[path] = f"{best.group} good={best.good} removed={100 * best.cost_reduction:.2f}%"
print(json.dumps({"import": imported, "cold": cold, "warm": times, "answers": answers, "file": phongfit.__file__}))
"""


def run(src: pathlib.Path) -> dict:
    """One fresh process's explains, with `src` first on its path."""
    env = {**os.environ, "PYTHONPATH": str(src), "PHONGFIT_CACHE_DIR": "off"}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    done = subprocess.run(
        [sys.executable, "-c", CHILD, *map(str, TARGETS)], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sources", nargs="+", type=pathlib.Path)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    results: dict[str, list[dict]] = {str(s): [] for s in args.sources}
    for i in range(args.runs):
        for src in args.sources:
            out = run(src.resolve())
            results[str(src)].append(out)
            warm = " ".join(f"{out['warm'][str(t)]:.2f}" for t in TARGETS)
            print(
                f"run {i + 1} {src}: import {out['import']:.2f} s, cold {out['cold']:.2f} s, warm {warm} s", flush=True
            )
    if args.json:
        print(json.dumps(results, indent=1))
        return
    print(f"\ntargets: {', '.join(t.stem for t in TARGETS)}")
    for src, runs in results.items():
        cold = statistics.median(r["cold"] for r in runs)
        warm = statistics.median(sum(r["warm"].values()) for r in runs)
        print(f"{src}: median cold {cold:.2f} s, median warm (all {len(TARGETS)} targets) {warm:.2f} s")
        for t in TARGETS:
            print(f"    {t.stem:<26} {runs[0]['answers'][str(t)]}")


if __name__ == "__main__":
    main()
