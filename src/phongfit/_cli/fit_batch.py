"""`phongfit fit-batch`: one fit per row of a manifest, each result appended to a JSON Lines file
as it comes, so that a re-run fits only the rows the file does not have yet. The rows are fitted
in chunks (`_batch.fit_chunk`) in this process or as tasks on a Dask cluster (a `LocalCluster`
of worker processes, or a running scheduler); only this process writes rows, so a task that
Dask runs again after its worker died writes its rows once."""

import argparse
import collections
import contextlib
import functools
import json
import logging
import pathlib
import sys
import time

from .. import _writes
from .._batch import Row, chunks, cut_incomplete, done_rows, error_row, fit_chunk, read_manifest, scene_of
from .._errors import PhongfitError
from ._checks import check
from ._flags import at_least_one, needs_free, solve, solve_options

RETRIES = 2  # the times Dask runs a task again after it raised (a worker's death is counted apart)


def add(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Fit the --free values of each row of MANIFEST (.csv with a header, or .jsonl: scene, target, and "
        "optionally mask and view, a JSON object of camera keys; relative names are the manifest's folder's) and "
        "append a JSON line per row to OUT as it is done: values, stderr, converged, cost, time, or an error. A "
        "re-run fits only the rows OUT does not have. Rows of one scene and view are fitted --batch-size at a time "
        "by fit_many, in this process, on a Dask LocalCluster of --workers processes, or on the Dask cluster whose "
        "scheduler is at --scheduler."
    )
    parser.add_argument("manifest", metavar="MANIFEST", help="the rows to fit, .csv or .jsonl")
    parser.add_argument("-o", "--output", required=True, metavar="OUT", help="results to append to (.jsonl)")
    solve(parser)
    parser.add_argument(
        "--batch-size", type=at_least_one, default=16, help="fits solved together in one task (default: %(default)s)"
    )
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=at_least_one, metavar="N", help="start a Dask LocalCluster of N processes")
    where.add_argument("--scheduler", metavar="ADDRESS", help="use a running Dask cluster, e.g. tcp://HOST:8786")
    parser.set_defaults(inputs={"manifest": "manifest"}, outputs={"output": "results"})


def run(args: argparse.Namespace) -> int:
    """Fit the manifest's rows that the output does not have yet, appending a row to it for each
    as it is done."""
    free, options = needs_free(args), solve_options(args)
    rows, out = read_manifest(args.manifest), pathlib.Path(args.output)
    done = done_rows(out)
    todo = [row for row in rows if row.key not in done]
    _check_free(todo or rows, free, options)
    if cut_incomplete(out):
        print(f"{args.output}: removed its last line, a row whose write was cut off; fitting that row again")
    print(f"{args.manifest}: {len(rows)} rows; {len(rows) - len(todo)} in {args.output} already, {len(todo)} to fit")
    sys.stdout.flush()
    counts, start = collections.Counter(), time.perf_counter()
    from tqdm import tqdm

    with tqdm(total=len(todo), unit="fit", file=sys.stderr, disable=None, dynamic_ncols=True) as bar:

        def write(written: list[dict]) -> None:
            for row in written:
                _writes.append(out, (json.dumps(row) + "\n").encode())
                counts["error" if "error" in row else "converged" if row["converged"] else "not converged"] += 1
            bar.update(len(written))

        unreadable, readable = _unreadable(todo)
        write(unreadable)
        task = functools.partial(fit_chunk, free=free, options=options, size=args.batch_size)
        failed = _execute(chunks(readable, args.batch_size), task, args.workers, args.scheduler, write)
    seconds, written = time.perf_counter() - start, sum(counts.values())
    print(
        f"wrote {written} rows to {args.output} in {seconds:.1f} s ({written / max(seconds, 1e-9):.2f} fits/s): "
        + ", ".join(f"{counts[k]} {k}" for k in ("converged", "not converged", "error"))
    )
    for reason in failed:
        print(f"not fitted (a re-run tries them again): {reason}", file=sys.stderr)
    return 1 if failed or counts["error"] or counts["not converged"] else 0


def _check_free(rows: list[Row], free: list[str], options: dict) -> None:
    """Refuse, before any fit, options no row could be fitted with: the solver and options, and
    free paths that the first row's scene (when it can be read) does not have."""
    from .._fit import FitOptions, solver_of
    from .._params import resolve

    solver_of(options.get("solver", "lm"), FitOptions(**{k: v for k, v in options.items() if k != "solver"}))
    try:
        check([(rows[0].scene_path, "scene")], [], False)
        scene = scene_of(rows[0])
    except (PhongfitError, OSError):
        return  # its rows' error rows say why
    for path in free:
        resolve(scene, path)


def _unreadable(rows: list[Row]) -> tuple[list[dict], list[Row]]:
    """(an error row for each row whose files the checks refuse, the other rows)."""
    errors, readable = [], []
    for row in rows:
        files = [(row.scene_path, "scene"), (row.target_path, "image")]
        files += [(row.mask, "image")] if row.mask not in (None, "alpha") else []
        try:
            check(files, [], False)
            readable.append(row)
        except (PhongfitError, OSError) as error:
            errors.append(error_row(row, error))
    return errors, readable


def _execute(parts: list[list[Row]], task, workers, scheduler, write) -> list[str]:
    """`write(task(part))` for each part: here (neither `workers` nor `scheduler`), or as Dask
    tasks, each part's rows written as its task ends. The parts whose tasks failed, and why."""
    if workers is None and scheduler is None:
        for part in parts:
            write(task(part))
        return []
    from distributed import as_completed

    failed = []
    with _client(workers, scheduler) as client:
        print(f"dask: {client.scheduler.address}, dashboard {client.dashboard_link}", flush=True)
        futures = {client.submit(task, part, pure=False, retries=RETRIES): part for part in parts}
        for future in as_completed(futures):
            try:
                write(future.result())
            except Exception as error:  # noqa: BLE001 (any task's failure: its rows are left for a re-run)
                rows = ", ".join(str(row.index) for row in futures[future])
                failed.append(f"rows {rows}: {type(error).__name__}: {error}")
    return failed


@contextlib.contextmanager
def _client(workers, scheduler):
    """A Dask client of the running scheduler at `scheduler`, or of a new `LocalCluster` of
    `workers` processes (one thread each: a worker fits one chunk at a time)."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        with Client(scheduler) as client:
            yield client
        return
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, silence_logs=logging.ERROR)
    with cluster, Client(cluster) as client:
        yield client
