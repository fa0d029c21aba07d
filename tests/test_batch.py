"""`phongfit fit-batch`: a row per manifest row, appended as each is done; a re-run fits only the
rows missing (a last row cut off mid-write among them); one compile per structure; a Dask
`LocalCluster` of two worker processes gives what one process gives, and a worker killed with
tasks in flight loses and duplicates nothing."""

import json
import os
import pathlib
import signal
import threading
import time

import numpy as np
import pytest
from test_cli_checks import light
from test_scale_out import FLOOR, FREE, TRUTHS

import phongfit
from phongfit import internals

VIEW = {"eye": [0.0, -10.0, 10.0]}  # farther: fewer covered pixels, another structure


def write_rows(folder, rows):
    """Targets rendered at `TRUTHS` (row k at TRUTHS[k], through VIEW where a row says so), the
    scene, and the manifest rows as (target, extra columns)."""
    (folder / "floor.json").write_text(json.dumps(FLOOR))
    scene = phongfit.load_scene(FLOOR)
    for k, (name, extra) in enumerate(rows):
        seen = internals.with_camera(scene, VIEW) if "view" in extra else scene
        _, render_fn = phongfit.parametrize(seen, FREE)
        phongfit.write_image(folder / name, np.asarray(render_fn({FREE[0]: np.asarray(TRUTHS[k], np.float32)})))


ROWS = [("t0.exr", {}), ("t1.exr", {"mask": "mask.png"}), ("t2.exr", {}), ("t3.exr", {}), ("v4.exr", {"view": VIEW})]


def csv_manifest(folder, rows) -> str:
    lines = ["scene,target,mask,view"]
    for name, extra in rows:
        view = json.dumps(extra["view"]).replace('"', '""') if "view" in extra else ""
        lines.append(f'floor.json,{name},{extra.get("mask", "")},"{view}"')
    (folder / "rows.csv").write_text("\n".join(lines) + "\n")
    return str(folder / "rows.csv")


def batch(manifest, output, *more) -> int:
    return internals.main(["fit-batch", manifest, "-o", output, "--free", *FREE, "--starts", "1", *more])


def results(path) -> dict:
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    by_key = {(r["row"], r["target"]): r for r in rows}
    assert len(by_key) == len(rows), "a row written twice"
    return by_key


@pytest.fixture(scope="module")
def one_process(tmp_path_factory):
    """The rows fitted in this process, two at a time, and the compiled programs that took."""
    folder = tmp_path_factory.mktemp("batch")
    write_rows(folder, ROWS)
    mask = np.ones((24, 24, 3))
    mask[:4] = 0
    phongfit.write_image(folder / "mask.png", mask)
    manifest = csv_manifest(folder, [*ROWS, ("missing.exr", {})])
    internals.PROGRAMS.clear()
    status = batch(manifest, str(folder / "out.jsonl"), "--batch-size", "2")
    return folder, manifest, status, len(internals.PROGRAMS)


def test_each_row_is_fitted_once_with_an_error_row_for_a_missing_file(one_process):
    folder, _, status, programs = one_process
    rows = results(folder / "out.jsonl")
    assert status == 1  # the missing file's row
    assert sorted(rows) == [(k, name) for k, name in enumerate([*(n for n, _ in ROWS), "missing.exr"])]
    assert "missing.exr: no such file" in rows[5, "missing.exr"]["error"]
    for k, (name, _) in enumerate(ROWS):
        row = rows[k, name]
        assert row["converged"] and row["steps"] > 0 and row["cost"] < 1e-8 and row["time"] > 0
        np.testing.assert_allclose(row["values"][FREE[0]], TRUTHS[k], rtol=1e-3)
        assert all(0 < s < 1e-3 for s in row["stderr"][FREE[0]])
    # two structures (the floor, and the floor through VIEW): one solve and one evaluation at the
    # solutions compiled each, the last chunk of one row padded to two fits and the masked row
    # padded to its chunk's pixels
    assert programs == 4


def test_a_rerun_fits_only_what_is_missing_and_compiles_nothing(one_process, capsys):
    folder, manifest, _, _ = one_process
    output = folder / "out.jsonl"
    before = output.read_bytes()
    assert batch(manifest, str(output)) == 0 and output.read_bytes() == before
    assert "6 rows; 6 in" in capsys.readouterr().out
    # a crash mid-write: the last row cut off part of the way through
    lines = before.splitlines(keepends=True)
    kept = [line for line in lines if json.loads(line)["row"] != 3]
    output.write_bytes(b"".join(kept) + next(line for line in lines if json.loads(line)["row"] == 3)[:40])
    compiled = len(internals.PROGRAMS)
    assert batch(manifest, str(output), "--batch-size", "2") == 0
    assert "removed its last line" in capsys.readouterr().out
    again = results(output)
    assert sorted(again) == sorted(results_of(before)) and len(internals.PROGRAMS) == compiled
    np.testing.assert_allclose(again[3, "t3.exr"]["values"][FREE[0]], TRUTHS[3], rtol=1e-3)


def results_of(data: bytes) -> dict:
    return {(r["row"], r["target"]): r for r in map(json.loads, data.splitlines())}


def test_a_bad_manifest_or_results_file_is_refused_before_any_work(tmp_path):
    (tmp_path / "floor.json").write_text(json.dumps(FLOOR))
    files = {
        "column.csv": "scene,target,light\nfloor.json,t.exr,0\n",
        "cell.csv": "scene,target\nfloor.json,\n",
        "view.csv": 'scene,target,view\nfloor.json,t.exr,"{eye"\n',
        "cells.csv": "scene,target\nfloor.json,t.exr,extra\n",
        "header.csv": "\n",
        "line.jsonl": '{"scene": "floor.json", "target": "t.exr"}\n[1, 2]\n',
        "mask.jsonl": '{"scene": "floor.json", "target": "t.exr", "mask": 3}\n',
        "ok.jsonl": '{"scene": "floor.json", "target": "t.exr"}\n',
        "bad.jsonl": '{"row": 0, "target": "t.exr"}\nnot a row\n',
    }
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    cases = [
        ("column.csv", "out.jsonl", "column.csv: line 1: unknown column 'light'"),
        ("cell.csv", "out.jsonl", "cell.csv: line 2: target: is required"),
        ("view.csv", "out.jsonl", "view.csv: line 2: view: is not JSON"),
        ("cells.csv", "out.jsonl", "cells.csv: line 2: has more cells"),
        ("header.csv", "out.jsonl", "header.csv: has no rows"),
        ("line.jsonl", "out.jsonl", "line.jsonl: line 2: must be a JSON object"),
        ("mask.jsonl", "out.jsonl", "mask.jsonl: line 1: mask: must be an image file"),
        ("rows.txt", "out.jsonl", "rows.txt: no such file"),
        ("ok.jsonl", "out.json", "out.json: cannot write .json; use .jsonl"),
        ("ok.jsonl", "bad.jsonl", "bad.jsonl: line 2: is not a row of phongfit fit-batch's results"),
        ("ok.jsonl", "ok.jsonl", "ok.jsonl: is an input"),
    ]
    found = light(tmp_path, [["fit-batch", m, "-o", o, "--free", *FREE, "--workers", "2"] for m, o, _ in cases])
    for (_, _, message), (status, out, err, heavy) in zip(cases, found):
        assert status == 2 and err.startswith("phongfit fit-batch: error: ") and message in err, err
        assert len(err.splitlines()) == 1 and out == "" and heavy == [], (err, out, heavy)
    assert not (tmp_path / "out.jsonl").exists()


def test_an_unknown_free_path_is_refused_before_any_fit(one_process, capsys):
    folder, manifest, _, _ = one_process
    assert internals.main(["fit-batch", manifest, "-o", str(folder / "new.jsonl"), "--free", "lights.3.position"]) == 2
    assert "lights.3" in capsys.readouterr().err and not (folder / "new.jsonl").exists()


def test_what_fit_many_refuses_for_a_scene_is_an_error_row_for_its_rows(tmp_path):
    spot = pathlib.Path(__file__).parents[1] / "fitting" / "scenes" / "spot_on_sphere.toml"
    phongfit.write_image(tmp_path / "t.exr", np.zeros((96, 96, 3)))
    (tmp_path / "rows.jsonl").write_text(json.dumps({"scene": str(spot), "target": "t.exr"}) + "\n")
    output = tmp_path / "out.jsonl"
    assert (
        internals.main(["fit-batch", str(tmp_path / "rows.jsonl"), "-o", str(output), "--free", "lights.0.spot_cutoff"])
        == 1
    )
    [row] = results(output).values()
    assert "lights.0.spot_cutoff" in row["error"] and "does not batch; use fit" in row["error"]


def jsonl_manifest(folder, rows) -> str:
    lines = [json.dumps({"scene": "floor.json", "target": name, **extra}) for name, extra in rows]
    (folder / "rows.jsonl").write_text("\n".join(lines) + "\n")
    return str(folder / "rows.jsonl")


def same_fits(rows: dict, reference: dict) -> None:
    for key, row in rows.items():
        np.testing.assert_allclose(row["values"][FREE[0]], reference[key]["values"][FREE[0]], rtol=1e-6)
        np.testing.assert_allclose(row["stderr"][FREE[0]], reference[key]["stderr"][FREE[0]], rtol=1e-4)


@pytest.mark.slow
def test_a_local_cluster_of_two_workers_gives_what_one_process_gives(one_process):
    folder = one_process[0]
    manifest = jsonl_manifest(folder, ROWS[:4])  # the same keys as the CSV's first four rows
    assert batch(manifest, str(folder / "two.jsonl"), "--batch-size", "2", "--workers", "2") == 0
    rows, reference = results(folder / "two.jsonl"), results(folder / "out.jsonl")
    assert sorted(rows) == sorted(reference)[:4]
    same_fits(rows, reference)


@pytest.mark.slow
def test_a_worker_killed_mid_batch_has_its_tasks_run_again_and_nothing_lost_or_written_twice(one_process):
    from distributed import Client, LocalCluster

    folder = one_process[0]
    manifest = jsonl_manifest(folder, ROWS[:4])
    output = folder / "killed.jsonl"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with Client(cluster) as client:
            pids = client.run(os.getpid)
            done = {}
            address = cluster.scheduler_address
            run = threading.Thread(
                target=lambda: done.update(
                    status=batch(manifest, str(output), "--batch-size", "1", "--scheduler", address)
                )
            )
            run.start()
            busy = []
            while not busy and run.is_alive():
                busy = [worker for worker, tasks in client.processing().items() if tasks]
                time.sleep(0.02)
            assert busy, "the batch ended before a task was seen running"
            os.kill(pids[busy[0]], signal.SIGKILL)  # a worker with a fit in flight
            run.join(timeout=600)
    assert done == {"status": 0}
    rows = results(output)
    assert sorted(rows) == sorted(results(folder / "out.jsonl"))[:4]
    same_fits(rows, results(folder / "out.jsonl"))
