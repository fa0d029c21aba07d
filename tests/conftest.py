"""The suite's fixtures and hooks; what test files share besides is in helpers.py.

One compilation cache for the whole session, so that what one pytest-xdist worker, test file or
`phongfit` command compiles, the others load: the controlling process makes a temporary folder
(removed at the end), or takes $PHONGFIT_TEST_CACHE_DIR (kept; "off": no cache), and its workers
inherit it through that variable. Every process of the session keeps its programs there: each
that runs tests, each command the tests run ($PHONGFIT_CACHE_DIR), each script (JAX's variables).
Tests of what a first run does, or of how long one takes, give their processes a folder of their
own (test_startup.py, test_bench.py) or none (`cache_off`)."""

import collections
import os
import shutil
import tempfile

import numpy as np
import pytest
from helpers import COUNTED

import phongfit

SESSION_CACHE = "PHONGFIT_TEST_CACHE_DIR"  # "off": the session without one
JAX_KEEPS_ALL = ("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES")


def pytest_configure(config):
    if not hasattr(config, "workerinput") and not os.environ.get(SESSION_CACHE):
        os.environ[SESSION_CACHE] = config.phongfit_made_cache = tempfile.mkdtemp(prefix="phongfit-test-cache-")
    os.environ["PHONGFIT_CACHE_DIR"] = os.environ[SESSION_CACHE]
    if _session_folder() is not None:  # and JAX's configuration in every process the tests start
        os.environ.update(dict.fromkeys(JAX_KEEPS_ALL, "0"), JAX_COMPILATION_CACHE_DIR=_session_folder())


def pytest_collection_modifyitems(items):
    """The files with the most slow tests first, each file's tests in its own order: pytest-xdist
    (`--dist loadfile --no-loadscope-reorder`) gives the files out in this order, so that no
    file of a few long tests is left to the end, where one worker runs it while the other waits."""
    slow = collections.Counter(item.path for item in items if item.get_closest_marker("slow"))
    items.sort(key=lambda item: -slow[item.path])


def pytest_unconfigure(config):
    if made := getattr(config, "phongfit_made_cache", None):
        shutil.rmtree(made, ignore_errors=True)


def _use_cache(folder: str | None) -> None:
    """JAX's persistent cache (and phongfit's store in it) in `folder` in this process; none if None."""
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    if jax.config.jax_compilation_cache_dir == folder:
        return
    if folder is None:
        jax.config.update("jax_compilation_cache_dir", None)
        compilation_cache.reset_cache()
    else:
        phongfit.enable_compilation_cache(folder)


def _session_folder() -> str | None:
    return None if os.environ[SESSION_CACHE] == "off" else os.environ[SESSION_CACHE]


@pytest.fixture(scope="session", autouse=True)
def _session_cache():
    """The session's cache in each process that runs tests, before any module's fixtures."""
    _use_cache(_session_folder())


@pytest.fixture(autouse=True)
def _session_cache_kept(_session_cache):
    """The session's cache back after a test that moved it (the bench turns it off)."""
    yield
    _use_cache(_session_folder())


@pytest.fixture
def cache_off(monkeypatch):
    """No persistent cache in the test, nor in the processes it starts: each compiles all it runs."""
    monkeypatch.setenv("PHONGFIT_CACHE_DIR", "off")
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    _use_cache(None)


@pytest.fixture
def approx():
    return lambda expected: pytest.approx(np.asarray(expected, dtype=float), abs=2e-6)


_COUNTS: dict[tuple[str, str], str] = {}


def pytest_runtest_logreport(report):
    """Keep the lines a test prints after "counted: " (its cases tried and passed); the last
    such line per test file and label wins, so a running tally shows its final count. Reports
    reach the controlling process under pytest-xdist too."""
    for line in report.capstdout.splitlines():
        if line.startswith(COUNTED):
            label = line[len(COUNTED) :].split(":", 1)[0]
            _COUNTS[report.nodeid.split("::")[0], label] = line[len(COUNTED) :]


def pytest_terminal_summary(terminalreporter):
    if _COUNTS:
        terminalreporter.section("cases counted by the tests")
        for (file, _), line in sorted(_COUNTS.items()):
            terminalreporter.write_line(f"{file}: {line}")
