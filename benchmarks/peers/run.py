"""The peers benchmark: phongfit and Mitsuba 3 doing the same task (task.py) the way each one's
own documentation does it, side by side, each fit in fresh processes: the cold time (from the
process's launch, imports included, to the end of its first fit) with its compiled-program disk
cache empty and then warm, the warm time (the median of more fits in the first process), a
render's time, the steps and the final relative error; then the ratios against issue 16's goals
(phongfit's default fit ≥ 10x faster warm than every peer, and no slower cold).

    python benchmarks/peers/run.py [--size N] [--repeats R] [--rounds K] [--peers NAME ...] [--write-docs]

--write-docs puts the table into docs/performance.md between its peers markers. PyTorch3D has no
Linux wheel on PyPI and is not among the peers.
"""

import argparse
import datetime
import json
import os
import pathlib
import platform
import subprocess
import sys
import tempfile
import textwrap
import time

import task

HERE = pathlib.Path(__file__).resolve().parent
DOCS = HERE.parents[1] / "docs" / "performance.md"
BEGIN, END = "<!-- peers table: begin (benchmarks/peers/run.py --write-docs) -->", "<!-- peers table: end -->"
# name: (its script, its arguments, what the table calls it)
PEERS = {
    "phongfit": ("phongfit_peer.py", [], "phongfit fit, default options"),
    "phongfit-1": ("phongfit_peer.py", ["--starts", "1"], "phongfit fit, starts=1"),
    "mitsuba": ("mitsuba_peer.py", [], "Mitsuba 3 Adam, direct, 4 spp"),
}
WARM_GOAL = 10.0  # phongfit's default fit at least this much faster warm than every peer


def child(script: str, arguments: list[str], home: pathlib.Path | None = None) -> dict:
    """Run a peer's script in a fresh process; its report, with `cold_s` from its launch."""
    env = dict(os.environ, HOME=str(home)) if home else None
    launched = time.time()
    done = subprocess.run([sys.executable, str(HERE / script), *arguments], capture_output=True, text=True, env=env)
    lines = [line for line in done.stdout.splitlines() if line.startswith("@@ ")]
    if done.returncode or not lines and "target" not in arguments:
        raise RuntimeError(f"{script} {' '.join(arguments)} failed:\n{done.stderr[-3000:]}")
    row = json.loads(lines[-1][3:]) if lines else {}
    if "cold_end" in row:
        row["cold_s"] = row.pop("cold_end") - launched
    return row


def measure(name: str, size: int, repeats: int, folder: pathlib.Path, round_: int) -> dict:
    """One peer's row in one round: its target (rendered once per script), then two fresh
    processes fitting it, their disk caches empty and then filled by the first."""
    script, extra, _ = PEERS[name]
    target = folder / f"{script}.{size}.npy"
    if not target.exists():
        skipped = child(script, ["target", str(target), "--size", str(size)]).get("skipped")
        if skipped:
            return {"skipped": skipped}
    cache = folder / f"{name}-cache-{round_}"
    cache.mkdir()
    # phongfit keeps JAX's persistent cache where --cache says; Dr.Jit its kernels in $HOME/.drjit
    place = (["--cache", str(cache)], None) if script == "phongfit_peer.py" else ([], cache)
    fit = ["fit", str(target), "--size", str(size), *extra, *place[0]]
    first = child(script, [*fit, "--repeats", str(repeats)], place[1])
    again = child(script, [*fit, "--repeats", "0"], place[1])
    return {**first, "cold_cached_s": again["cold_s"]}


def best(rows: list[dict]) -> dict:
    """One row of a peer's rounds: each time the least of the rounds', the rest the first's."""
    if "skipped" in rows[0]:
        return rows[0]
    times = [key for key in rows[0] if key.endswith("_s")]
    return {**rows[0], **{key: min(r[key] for r in rows) for key in times}}


def machine() -> str:
    model = next(
        (line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")),
        platform.processor(),
    )
    return f"{os.cpu_count()} cores (nproc), {model}, {platform.platform()}"


def table(rows: dict, size: int, repeats: int, rounds: int, started: str, loads: tuple) -> str:
    versions = sorted({r["versions"] for r in rows.values() if "versions" in r})
    lines = [
        f"peers benchmark, {started}, {size}x{size}: a point light's position and a roughness or shininess "
        f"from {round((task.START - 1) * 100)}% off, to a relative error < {task.TOLERANCE:g}",
        f"machine: {machine()}; load average {loads[0]:.2f} at the start, {loads[1]:.2f} at the end",
        f"python {platform.python_version()}; {'; '.join(versions)}",
        "",
        f"{'peer':32} {'render ms':>9} {'warm fit s':>10} {'cold s':>7} {'cold, cache warm s':>18} "
        f"{'steps':>5} {'final error':>11} {'imports s':>9} {'first fit s':>11}",
    ]
    for name, r in rows.items():
        title = PEERS[name][2]
        if "skipped" in r:
            lines.append(f"{title:32} skipped: {r['skipped']}")
            continue
        lines.append(
            f"{title:32} {r['forward_s'] * 1e3:9.2f} {r['warm_s']:10.3f} {r['cold_s']:7.2f} {r['cold_cached_s']:18.2f} "
            f"{r['steps']:5d} {r['error']:11.2e} {r['import_s']:9.2f} {r['first_fit_s']:11.2f}"
        )
    notes = (
        f"times: the least of {rounds} rounds, each running the peers in turn. warm fit: the median of {repeats} "
        "fits after the first in one process. cold: a fresh process from its "
        "launch to its first fit's end (interpreter, imports, scene, target read, compiles, fit), its disk cache of "
        "compiled programs empty (phongfit: JAX's persistent cache, Dr.Jit: ~/.drjit); cache warm: the next process, "
        "with the cache the first one filled. steps: phongfit's final solve (the default first explores 8 starts, at "
        "most 8 steps each, on a coarse grid of the pixels); Mitsuba's Adam steps, a render and its backward pass "
        "each. first fit: the cold process's, after its imports; of it phongfit's compile_time (tracing and "
        "compiling its solves): "
        + ", ".join(f"{PEERS[n][2]} {r['compile_s']:.2f} s" for n, r in rows.items() if "compile_s" in r)
        + "."
    )
    lines += ["", *textwrap.wrap(notes, 110)]
    lines += verdicts(rows)
    return "\n".join(lines)


def ratios(peer: dict, ours: dict) -> dict:
    """The peer's times over ours, by what was timed: > 1 where phongfit is faster."""
    return {key: peer[key] / ours[key] for key in ("warm_s", "cold_s", "cold_cached_s", "forward_s")}


def verdicts(rows: dict) -> list[str]:
    """The ratios of every peer to phongfit's two rows, and issue 16's goals met or not."""
    ours = {n: r for n, r in rows.items() if n.startswith("phongfit") and "skipped" not in r}
    theirs = {n: r for n, r in rows.items() if not n.startswith("phongfit") and "skipped" not in r}
    lines = ["", "ratios (peer / phongfit; > 1: phongfit faster):"]
    for peer, p in theirs.items():
        for name, r in ours.items():
            x = ratios(p, r)
            lines.append(
                f"  {PEERS[peer][2]} / {PEERS[name][2]}: warm {x['warm_s']:.2f}x, cold {x['cold_s']:.2f}x, "
                f"cold with caches warm {x['cold_cached_s']:.2f}x, render {x['forward_s']:.2f}x"
            )
    if "phongfit" in ours and theirs:
        lines.append("issue 16's goals (phongfit's default fit against every peer):")
        for peer, p in theirs.items():
            x, them = ratios(p, ours["phongfit"]), PEERS[peer][2]
            met = lambda ok: "MET" if ok else "NOT MET"
            lines += [
                f"  [{met(x['warm_s'] >= WARM_GOAL)}] >= {WARM_GOAL:g}x faster warm than {them}: {x['warm_s']:.2f}x",
                f"  [{met(x['cold_s'] >= 1)}] no slower cold than {them}: {x['cold_s']:.2f}x "
                f"(with both disk caches warm: {x['cold_cached_s']:.2f}x, {met(x['cold_cached_s'] >= 1).lower()})",
            ]
    return lines


def write_docs(page: str, text: str) -> str:
    """`page` with the text between its peers markers replaced by `text` as a code block."""
    if page.count(BEGIN) != 1 or page.count(END) != 1 or page.index(BEGIN) > page.index(END):
        raise ValueError(f"{DOCS}: needs one {BEGIN!r} and, after it, one {END!r}")
    head, rest = page.split(BEGIN)
    return f"{head}{BEGIN}\n```text\n{text}\n```\n{END}{rest.split(END, 1)[1]}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=task.SIZE, help=f"image width and height (default {task.SIZE})")
    parser.add_argument("--repeats", type=int, default=3, help="warm fits in the first process (default 3)")
    parser.add_argument("--rounds", type=int, default=2, help="rounds of every peer in turn (default 2)")
    parser.add_argument("--peers", nargs="+", choices=list(PEERS), default=list(PEERS), help="the rows to run")
    parser.add_argument("--write-docs", action="store_true", help=f"put the table into {DOCS.name}")
    args = parser.parse_args()
    started = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as folder:
        rounds = []
        for k in range(args.rounds):  # the peers in turns, so that the machine's load falls on all alike
            rounds.append({})
            for name in args.peers:
                print(f"round {k + 1}: {name} ...", file=sys.stderr, flush=True)
                rounds[-1][name] = measure(name, args.size, args.repeats, pathlib.Path(folder), k)
    rows = {name: best([r[name] for r in rounds]) for name in args.peers}
    text = table(rows, args.size, args.repeats, args.rounds, started, (load, os.getloadavg()[0]))
    print(text)
    if args.write_docs:
        DOCS.write_text(write_docs(DOCS.read_text(encoding="utf-8"), text), encoding="utf-8")
        print(f"wrote the table into {DOCS}", file=sys.stderr)


if __name__ == "__main__":
    main()
