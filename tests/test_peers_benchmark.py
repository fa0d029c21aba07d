"""benchmarks/peers: phongfit's row of the table, run at a small size, is well formed and
reaches the task's tolerance; the table goes into docs/performance.md between its markers, the
rest of the page kept. Mitsuba's row is not run here (Mitsuba is optional)."""

import pathlib
import subprocess
import sys

import pytest

PEERS = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "peers"


@pytest.mark.slow
def test_phongfit_row_at_a_small_size():
    done = subprocess.run(
        [
            sys.executable,
            str(PEERS / "run.py"),
            "--size",
            "24",
            "--repeats",
            "1",
            "--rounds",
            "1",
            "--peers",
            "phongfit-1",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    title = "phongfit fit, starts=1"
    (row,) = [line for line in done.stdout.splitlines() if line.startswith(title)]
    render_ms, warm, cold, cold_cached, steps, error, imports, first = map(float, row[len(title) :].split())
    assert 0 < render_ms < 1e3 and 0 < warm < cold and 0 < cold_cached and 0 < imports < cold
    assert warm < first < cold
    assert steps == int(steps) >= 1 and error < 1e-3


def test_the_table_goes_between_the_markers(monkeypatch):
    monkeypatch.syspath_prepend(str(PEERS))
    import run

    page = run.DOCS.read_text(encoding="utf-8")
    written = run.write_docs(page, "a table")
    head, tail = page.split(run.BEGIN)[0], page.split(run.END)[1]
    assert written == f"{head}{run.BEGIN}\n```text\na table\n```\n{run.END}{tail}"
    assert run.write_docs(written, "another") == run.write_docs(page, "another")
    with pytest.raises(ValueError, match="needs one"):
        run.write_docs(page.replace(run.END, ""), "a table")
