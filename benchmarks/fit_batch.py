"""Throughput of `phongfit fit-batch`, in targets per second, side by side in one run: against
`phongfit fit` run once per target in a shell loop, and in one process against a Dask
`LocalCluster` of worker processes.

The targets are renders of the ShadedCylinder at a reduced size, each with the light moved to
a random position; every method fits the light's position to them from the scene's own. Every
command runs as a fresh process, timed from its start to its end (interpreter, imports,
compiles, fits, writes), with one JAX persistent compilation cache for all, warmed for each
method by an untimed run first, as a machine that has fitted this structure before has it.

    python benchmarks/fit_batch.py [--targets 64] [--loop 4] [--size 48] [--workers 2] [--json]
"""

import argparse
import json
import os
import pathlib
import platform
import re
import subprocess
import sys
import tempfile
import time

import numpy as np

import phongfit
from phongfit import internals

FREE = ["lights.0.position"]


def make_targets(folder: pathlib.Path, count: int, size: int) -> pathlib.Path:
    """The scene file, `count` targets and a manifest of them; the manifest's path."""
    scene = internals.with_camera(phongfit.default_scene(), {"width": size, "height": size})
    phongfit.save_scene(scene, folder / "scene.toml")
    _, render_fn = phongfit.parametrize(scene, FREE)
    rng = np.random.default_rng(0)
    start = np.asarray(scene.lights[0].position[:3])
    lines = ["scene,target"]
    for k in range(count):
        position = start + rng.uniform(-15, 15, 3)
        phongfit.write_image(folder / f"t{k:04d}.exr", np.asarray(render_fn({FREE[0]: position.astype(np.float32)})))
        lines.append(f"scene.toml,t{k:04d}.exr")
    (folder / "all.csv").write_text("\n".join(lines) + "\n")
    return folder / "all.csv"


def timed(command: list[str], env: dict) -> tuple[float, float | None]:
    """The command's wall time, and the fits per second its last line says (fit-batch's own
    rate, from its start of work: after the interpreter's start and the imports)."""
    t0 = time.perf_counter()
    done = subprocess.run(command, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if done.returncode not in (0, 1):
        sys.exit(f"{' '.join(command)} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    said = re.search(r"\(([0-9.]+) fits/s\)", done.stdout)
    return seconds, float(said.group(1)) if said else None


def manifest_of(folder: pathlib.Path, name: str, rows: list[str]) -> str:
    (folder / name).write_text("scene,target\n" + "\n".join(rows) + "\n")
    return str(folder / name)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--targets", type=int, default=64, help="targets for the batch runs (default: 64)")
    parser.add_argument("--loop", type=int, default=4, help="targets for the loop of phongfit fit (default: 4)")
    parser.add_argument("--size", type=int, default=48, help="image width and height (default: 48)")
    parser.add_argument("--batch-size", type=int, default=16, help="fit-batch's --batch-size (default: 16)")
    parser.add_argument("--workers", type=int, default=2, help="LocalCluster worker processes (default: 2)")
    parser.add_argument("--json", action="store_true", help="print the measurements as JSON too")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        folder = pathlib.Path(scratch)
        manifest = make_targets(folder, args.targets, args.size)
        env = {**os.environ, "PHONGFIT_CACHE_DIR": str(folder / "cache")}
        rows = manifest.read_text().splitlines()[1:]
        command = [sys.executable, "-m", "phongfit"]
        fit = lambda k: [
            *command,
            "fit",
            str(folder / "scene.toml"),
            "--target",
            str(folder / f"t{k:04d}.exr"),
            "--free",
            *FREE,
            "--starts",
            "1",
        ]
        batch = lambda m, out, *more: [
            *command,
            "fit-batch",
            m,
            "-o",
            str(folder / out),
            "--free",
            *FREE,
            "--starts",
            "1",
            "--batch-size",
            str(args.batch_size),
            *more,
        ]
        warm = manifest_of(folder, "warm.csv", rows[: args.batch_size])
        print(
            f"{args.targets} targets of {args.size}x{args.size}, free {', '.join(FREE)}; warming the cache",
            file=sys.stderr,
            flush=True,
        )
        timed(fit(0), env)
        timed(batch(warm, "warm1.jsonl"), env)
        timed(batch(warm, "warm2.jsonl", "--workers", str(args.workers)), env)
        measured = {}
        print("phongfit fit in a loop", file=sys.stderr, flush=True)
        loop = sum(timed(fit(k), env)[0] for k in range(args.loop))
        measured["phongfit fit, a process per target"] = (args.loop, (loop, None))
        print("fit-batch, one process", file=sys.stderr, flush=True)
        measured["fit-batch, one process"] = (args.targets, timed(batch(str(manifest), "one.jsonl"), env))
        print(f"fit-batch --workers {args.workers}", file=sys.stderr, flush=True)
        seconds = timed(batch(str(manifest), "many.jsonl", "--workers", str(args.workers)), env)
        measured[f"fit-batch --workers {args.workers} (LocalCluster)"] = (args.targets, seconds)
        for out in ("one.jsonl", "many.jsonl"):
            done = [json.loads(line) for line in (folder / out).read_text().splitlines()]
            assert len(done) == args.targets and all(r.get("converged") for r in done), out
    report(measured, args)


def report(measured: dict, args) -> None:
    cpu = re.sub(r"\s+", " ", platform.processor() or platform.machine())
    print(f"phongfit fit-batch throughput, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(
        f"machine: {cpu}, os.cpu_count() = {os.cpu_count()}, load average {os.getloadavg()[0]:.1f} at the end; "
        f"jax {__import__('jax').__version__}, python {platform.python_version()}"
    )
    print(f"targets {args.size}x{args.size}, --free {' '.join(FREE)} --starts 1, --batch-size {args.batch_size}")
    loop_rate = None
    rows = []
    for name, (count, (seconds, own)) in measured.items():
        rate = count / seconds
        loop_rate = loop_rate or rate
        rows.append((name, count, seconds, rate, rate / loop_rate, own))
    one_rate = rows[1][3]
    print(
        f"\n{'method':<40} {'targets':>7} {'wall s':>7} {'targets/s':>9} {'x loop':>7} {'x one process':>13} "
        f"{'own rate':>9}"
    )
    for name, count, seconds, rate, ratio, own in rows:
        own = f"{own:.2f}" if own is not None else "-"
        print(f"{name:<40} {count:>7} {seconds:>7.1f} {rate:>9.2f} {ratio:>7.1f} {rate / one_rate:>13.2f} {own:>9}")
    print("own rate: the fits/s fit-batch says, from its start of work (after the interpreter's start and imports)")
    if args.json:
        print(json.dumps({name: {"targets": c, "seconds": s, "own_rate": o} for name, c, s, _, _, o in rows}))


if __name__ == "__main__":
    main()
