import os

import numpy as np
import pytest

import phongfit

# The command turns on JAX's persistent compilation cache in the user's cache folder: not in tests
# (those of the cache give their subprocesses a folder of their own).
os.environ["PHONGFIT_CACHE_DIR"] = "off"


def one_vertex_scene(
    *,
    vertex=(0.0, 0.0, 0.0),
    normal=(0.0, 0.0, 1.0),
    lights=(),
    material=None,
    light_model=None,
    camera=None,
    **obj,
):
    """A scene whose first object's vertex 0 is `vertex` with `normal` (object coordinates);
    the camera looks down −z from (0, 0, 10) unless given, so world = eye + (0, 0, −10)."""
    far = [[100.0, 0.0, 0.0], [0.0, 100.0, 0.0]]
    scene = {
        "camera": camera or {"eye": [0.0, 0.0, 10.0], "center": [0.0, 0.0, 0.0], "width": 8, "height": 8},
        "light_model": {"ambient": [0.0, 0.0, 0.0, 1.0], **(light_model or {})},
        "lights": list(lights),
        "objects": [
            {
                "mesh": {
                    "vertices": [list(vertex), *far],
                    "normals": [list(normal), [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]],
                    "faces": [[0, 1, 2]],
                },
                "material": material or {},
                **obj,
            }
        ],
    }
    return scene


def lit(scene, side=0):
    """RGBA at vertex 0 of object 0: front (side 0) or back (side 1)."""
    return phongfit.shade_vertices(scene)[0][side][0]


@pytest.fixture
def approx():
    return lambda expected: pytest.approx(np.asarray(expected, dtype=float), abs=2e-6)


COUNTED = "counted: "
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
