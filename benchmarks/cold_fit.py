"""`phongfit fit` as a user types it, in fresh processes: cold (an empty compilation cache) and
warm (the cache a first run filled), side by side, against issue 16's targets (≤ 4 s cold,
≤ 2 s warm), with each run's breakdown: interpreter and `import phongfit`, compile (tracing
and compiling the solves, or loading them), solve, and the rest (scene, visibility, target,
evaluation, report). The fit is the ShadedCylinder at 256², light position and shininess free,
to a PNG rendered from changed values.

    python benchmarks/cold_fit.py [--runs N] [--tty] [--json]

--tty runs each fit on a pseudo-terminal, as a user's shell does: the command then prints its
progress, and the solve that reports its steps is not one JAX's persistent cache keeps.
"""

import argparse
import json
import os
import pathlib
import pty
import re
import statistics
import subprocess
import sys
import tempfile
import time

import phongfit

SCENE = pathlib.Path(phongfit.__file__).parent / "scenes" / "shaded_cylinder.toml"
FREE = ["lights.0.position", "objects.cylinder.material.shininess"]
CHANGED = {
    "position = [50.0, 100.0, 30.0, 1.0]": "position = [40.0, 80.0, 50.0, 1.0]",
    "shininess = 10.0": "shininess = 25.0",
}
TARGETS = {"cold": 4.0, "warm": 2.0}  # seconds, issue 16

# The child: `import phongfit` timed, then the command's own main() on the user's arguments.
CHILD = """
import sys, time
start = time.perf_counter()
import phongfit
from phongfit.internals import main
imported = time.perf_counter()
status = main(sys.argv[1:])
print(f"@@ import {imported - start:.3f} main {time.perf_counter() - imported:.3f}", flush=True)
sys.exit(status)
"""


def target(folder: pathlib.Path) -> pathlib.Path:
    text = SCENE.read_text()
    for old, new in CHANGED.items():
        text = text.replace(old, new)
    changed = folder / "changed.toml"
    changed.write_text(text)
    return phongfit.write_image(folder / "target.png", phongfit.render(phongfit.load_scene(changed)))


def run(png: pathlib.Path, cache: pathlib.Path, tty: bool) -> dict:
    """One fresh process's fit: its wall time and breakdown."""
    argv = [sys.executable, "-c", CHILD, "fit", str(SCENE), "--target", str(png), "--free", *FREE]
    env = {**os.environ, "PHONGFIT_CACHE_DIR": str(cache)}
    start = time.perf_counter()
    if tty:
        controller, terminal = pty.openpty()
        child = subprocess.Popen(argv, env=env, stdout=terminal, stderr=subprocess.STDOUT)
        os.close(terminal)
        chunks = []
        while True:
            try:
                chunk = os.read(controller, 65536)
            except OSError:  # the child closed the terminal
                break
            if not chunk:
                break
            chunks.append(chunk)
        child.wait()
        os.close(controller)
        output = b"".join(chunks).decode()
    else:
        output = subprocess.run(argv, env=env, capture_output=True, text=True).stdout
    wall = time.perf_counter() - start
    if "@@ import" not in output:
        raise RuntimeError(f"the fit failed:\n{output[-2000:]}")
    imported, main = map(float, re.search(r"@@ import (\S+) main (\S+)", output).groups())
    compile_s, solve_s = map(float, re.search(r"time: compile (\S+) s, solve (\S+) s", output).groups())
    return {
        "wall_s": wall,
        "start_and_import_s": wall - main,
        "import_s": imported,
        "compile_s": compile_s,
        "solve_s": solve_s,
        "rest_s": main - compile_s - solve_s,
        "loaded_from_cache": output.count("loaded from the compilation cache"),
    }


def summary(rows: list[dict]) -> dict:
    return {
        key: {"min": min(r[key] for r in rows), "median": statistics.median(r[key] for r in rows)} for key in rows[0]
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3, help="fresh processes of each kind (default 3)")
    parser.add_argument("--tty", action="store_true", help="run the fits on a pseudo-terminal")
    parser.add_argument("--json", action="store_true", help="print the measurements as JSON")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        folder = pathlib.Path(folder)
        png = target(folder)
        rows = {"cold": [], "warm": []}
        for k in range(args.runs):  # interleaved, so that the machine's load falls on both alike
            rows["cold"].append(run(png, folder / f"cold{k}", args.tty))
            rows["warm"].append(run(png, folder / "cold0", args.tty))
    results = {kind: summary(r) for kind, r in rows.items()}
    if args.json:
        print(json.dumps({"runs": rows, "summary": results}, indent=2))
        return
    print(f"phongfit fit {SCENE.name} at 256², --free {' '.join(FREE)}; {args.runs} fresh processes each")
    print(f"{'':6} {'wall':>13} {'start+import':>13} {'compile':>13} {'solve':>13} {'rest':>13}   (min / median, s)")
    for kind, s in results.items():
        cells = [f"{s[k]['min']:5.2f} / {s[k]['median']:5.2f}" for k in ("wall_s", "start_and_import_s", "compile_s")]
        cells += [f"{s[k]['min']:5.2f} / {s[k]['median']:5.2f}" for k in ("solve_s", "rest_s")]
        print(f"{kind:6} " + " ".join(f"{c:>13}" for c in cells))
    for kind, limit in TARGETS.items():
        best = results[kind]["wall_s"]["min"]
        verdict = "met" if best <= limit else "not met"
        print(f"{kind} fit ≤ {limit:g} s: {verdict} ({best:.2f} s at best, {best / limit:.2f}x the target)")
    print(f"warm / cold: {results['warm']['wall_s']['median'] / results['cold']['wall_s']['median']:.2f} (medians)")


if __name__ == "__main__":
    main()
