"""Hostile and broken input: every case ends in a one-line SceneError naming the file and the key
(from the CLI: exit code 2, one line on stderr, no traceback, nothing written) or in a correct
result, and nothing allocates without bound. Each test counts its cases and how they ended."""

import collections
import copy
import json
import math
import pathlib
import pickle
import re
import tomllib

import jax
import numpy as np
import pytest
from helpers import COUNTED
from hypothesis import HealthCheck, given, settings, strategies as st

import phongfit
from phongfit import internals

ROOT = pathlib.Path(__file__).resolve().parents[1]
DEFAULT = pathlib.Path(phongfit.__file__).parent / "scenes" / "shaded_cylinder.toml"
SCENES = [DEFAULT, *sorted((ROOT / "fitting" / "scenes").glob("*.toml"))]
PROBLEMS = sorted((ROOT / "fitting").glob("*.toml"))


def fuzz(examples: int):
    """Hypothesis, the same cases on every run and no time limit per case."""
    return settings(
        derandomize=True, deadline=None, database=None, max_examples=examples, suppress_health_check=list(HealthCheck)
    )


# values that are wrong somewhere: every JSON type, NaN and the infinities, numbers too large or
# too small for float32, integers past int64, and nesting
JUNK = [
    "x",
    True,
    None,
    [],
    {},
    [1, "a", None],
    {"a": {"b": [1]}},
    math.nan,
    -math.inf,
    -1e300,
    1e-300,
    1e19,
    -1,
    0,
    2**63,
    10**400,
    [[0.0] * 4] * 4,
]
TOML_JUNK = [
    '"x"',
    "true",
    "nan",
    "-inf",
    "1e300",
    "1e-300",
    "[]",
    "{}",
    "[[1, 2]]",
    "{ a = { b = [1] } }",
    "9223372036854775807",
    "-1",
    "0",
    "[nan, 1, 1, 1]",
    "1979-05-27T07:32:00Z",
]
COARSE = {"subdivisions": 1, "major_sections": 8, "minor_sections": 4}


def small(data: dict) -> dict:
    """The scene at 8x8 pixels with coarse primitives: the cases exercise the reader, not the
    rasteriser."""
    data = copy.deepcopy(data)
    camera = data.setdefault("camera", {})
    camera.update(width=8, height=8)
    camera.pop("aspect", None)
    for obj in data.get("objects", []):
        obj["mesh"].update({k: v for k, v in COARSE.items() if k in obj["mesh"]})
    return data


def small_text(scene: pathlib.Path) -> str:
    """The scene file's text, small as `small` makes it, without its comments."""
    lines = [line for line in scene.read_text().splitlines() if not line.startswith(("width", "height", "#"))]
    lines = [re.sub("(" + "|".join(COARSE) + r") = \d+", lambda m: f"{m[1]} = {COARSE[m[1]]}", line) for line in lines]
    lines.insert(lines.index("[camera]") + 1, "width = 8\nheight = 8")
    return "\n".join(lines) + "\n"


def load(path) -> dict:
    return tomllib.loads(pathlib.Path(path).read_text())


class Tally:
    """How each case ended: a clean error or a checked result."""

    def __init__(self, name: str):
        self.name = name
        self.counts = collections.Counter()

    def __call__(self, kind: str):
        self.counts[kind] += 1

    def report(self, minimum: int) -> None:
        total = sum(self.counts.values())
        print(f"{COUNTED}{self.name}: {total} cases: " + ", ".join(f"{n} {k}" for k, n in sorted(self.counts.items())))
        assert total >= minimum


def check_error(error: phongfit.SceneError, source: str) -> None:
    """One line, starting with the file, naming a key unless the file itself is unreadable."""
    text = str(error)
    assert "\n" not in text and text.startswith(f"{source}: "), text
    assert error.key or error.message.startswith(("not valid", "cannot read", "a scene file")), text


def check_result(scene: phongfit.Scene, shade: bool = True) -> None:
    """A scene that loads holds finite values, and (`shade`) the evaluator lights it to finite
    colours in [0, 1]."""
    values = jax.tree_util.tree_leaves(scene.lighting)
    assert all(np.all(np.isfinite(v)) for v in values if np.asarray(v).dtype.kind == "f")
    if not shade:
        return
    for front, back in phongfit.shade_vertices(scene):
        for colours in (front, back):
            assert np.all(np.isfinite(colours)) and colours.min() >= 0 and colours.max() <= 1


def outcome(tally: Tally, source: str, read, shade: bool = True) -> None:
    """`shade`: light a scene that loads (a compilation for each new structure of scene; the
    cases that replace a number by a number keep the structure)."""
    try:
        scene = read()
    except phongfit.SceneError as error:
        check_error(error, source)
        tally("clean errors")
        return
    check_result(scene, shade)
    tally("results")


def is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def paths(value, prefix=()):
    """Every place in nested tables and arrays, the containers included (of an array of
    numbers, its first item)."""
    if isinstance(value, dict):
        for key, item in value.items():
            yield (*prefix, key)
            yield from paths(item, (*prefix, key))
    elif isinstance(value, list):
        for k, item in enumerate(value if value and isinstance(value[0], dict) else value[:1]):
            yield (*prefix, k)
            yield from paths(item, (*prefix, k))


def replaced(data, path, value):
    data = copy.deepcopy(data)
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return data


# -- scene files -------------------------------------------------------------------------------


def test_wrong_value_at_every_key(tmp_path):
    """Each value of each shipped scene (and each table and array) replaced by each of JUNK, read
    from a JSON file; a key the scenes share is tried in the first that has it."""
    tally = Tally("wrong values at every key of the shipped scenes")
    file, seen = tmp_path / "s.json", set()
    for scene in SCENES:
        data = small(load(scene))
        for path in paths(data):
            generic = tuple("#" if isinstance(k, int) and path[0] not in ("lights", "objects") else k for k in path)
            if generic in seen:
                continue
            seen.add(generic)
            for value in JUNK:
                file.write_text(json.dumps(replaced(data, path, value)))
                outcome(tally, str(file), lambda: phongfit.load_scene(file), shade=is_number(value))
    tally.report(len(seen) * len(JUNK))
    assert tally.counts["clean errors"] > 0.8 * len(seen) * len(JUNK)


def test_wrong_literal_on_every_toml_line(tmp_path):
    """Each `key = value` line of each shipped scene with its value replaced by each TOML literal
    of TOML_JUNK (a date too), and a line of an unknown key after each; a line the scenes share
    is tried in the first that has it."""
    file, seen = tmp_path / "s.toml", set()
    tally = Tally("TOML literals on every line of the shipped scenes")
    for scene in SCENES:
        lines = small_text(scene).splitlines()
        section = ""
        for k, line in enumerate(lines):
            section = line if line.startswith("[") else section
            if " = " not in line or (section, line) in seen:
                continue
            seen.add((section, line))
            key = line.split(" = ")[0]
            for literal in [*TOML_JUNK, None]:
                text = [f"{key} = {literal}" if literal else line + f"\n{key}_x = 1"]
                file.write_text("\n".join(lines[:k] + text + lines[k + 1 :]) + "\n")
                number = literal is not None and literal[-1].isdigit() and "T" not in literal
                outcome(tally, str(file), lambda: phongfit.load_scene(file), shade=number)
    tally.report(len(seen) * (len(TOML_JUNK) + 1))


@pytest.mark.parametrize(
    "scene, suffix",
    [(DEFAULT, ".toml"), (DEFAULT, ".json"), (SCENES[1], ".toml")],
    ids=["shaded_cylinder.toml", "shaded_cylinder.json", SCENES[1].name],
)
def test_truncated_files(scene, suffix, tmp_path):
    """The file cut at every 4th character: a parse error naming the file, or (cut at a line
    end) the scene the remaining lines describe."""
    text = pathlib.Path(scene).read_text() if suffix == ".toml" else json.dumps(small(load(scene)), indent=1)
    file = tmp_path / f"cut{suffix}"
    tally = Tally(f"truncated {scene.stem}{suffix}")
    for end in range(0, len(text), 4):
        file.write_text(text[:end])
        outcome(tally, str(file), lambda: phongfit.load_scene(file))
    tally.report(len(text) // 4)
    assert tally.counts["clean errors"] > 0


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_deeply_nested_and_binary_files(suffix, tmp_path, capsys):
    """Arrays nested 100000 deep (past Python's recursion limit), a key given twice, a top level
    that is no table, binary junk, and a file that is not UTF-8: a clean error from load_scene,
    and from the CLI (render, and fit, which first asks whether a .toml is a fitting problem)."""
    json_cases = {
        "deep": '{"camera": {"eye": ' + "[" * 100_000 + "]" * 100_000 + "}}",
        "top_level": "[1, 2]",
        "twice": '{"camera": {"width": 8, "width": 9}}',
    }
    toml_cases = {
        "deep": "[camera]\neye = " + "[" * 100_000 + "]" * 100_000 + "\n",
        "twice": "[camera]\nwidth = 8\nwidth = 9\n",
    }
    cases = {
        **(json_cases if suffix == ".json" else toml_cases),
        "binary": bytes(range(256)) * 16,
        "latin1": "[camera]\n# caf\xe9\n".encode("latin-1"),
    }
    target = phongfit.write_image(tmp_path / "target.png", np.zeros((8, 8, 3)))
    for name, content in cases.items():
        path = tmp_path / f"{name}{suffix}"
        path.write_bytes(content.encode() if isinstance(content, str) else content)
        with pytest.raises(phongfit.SceneError) as caught:
            phongfit.load_scene(path)
        check_error(caught.value, str(path))
        for command in (
            ("render", path, "-o", tmp_path / "x.png"),
            ("fit", path, "--target", target, "--free", SHININESS),
        ):
            assert refused(capsys, *command).endswith(str(caught.value))


junk = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=3),
    max_leaves=12,
)


@fuzz(200)
@given(data=st.data())
def nested_junk_case(data):
    base = small(load(DEFAULT))
    where = data.draw(st.sampled_from(list(paths(base))))
    value = data.draw(junk)
    if data.draw(st.booleans()):
        where = (*where[:-1], data.draw(st.sampled_from(["extra", "Lights", "position ", "0"])))
        container = base
        for key in where[:-1]:
            container = container[key]
        if not isinstance(container, dict):
            return
    outcome(NESTED, "the scene", lambda: phongfit.load_scene(replaced(base, where, value)), shade=is_number(value))


NESTED = Tally("nested junk")


def test_nested_junk_anywhere():
    """Hypothesis: junk (any JSON-like value, nested) at any place of the default scene, or
    added under a new key."""
    nested_junk_case()
    NESTED.report(150)


# -- meshes ------------------------------------------------------------------------------------

TRIANGLE = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
MESHES = [
    {"vertices": [], "faces": []},
    {"vertices": TRIANGLE, "faces": []},
    {"vertices": TRIANGLE, "faces": [[0, 1, 3]]},
    {"vertices": TRIANGLE, "faces": [[0, 1, -1]]},
    {"vertices": TRIANGLE, "faces": [[0, 1]]},
    {"vertices": TRIANGLE, "faces": [[0, 1, 2, 0]]},
    {"vertices": TRIANGLE, "faces": [[0, 1, 2.5]]},
    {"vertices": TRIANGLE, "faces": [[0, 0, 0]]},  # zero area
    {"vertices": [[0.0, 0.0, 0.0]] * 3, "faces": [[0, 1, 2]]},  # zero area, three vertices
    {"vertices": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]], "faces": [[0, 1, 2]]},  # collinear
    {"vertices": TRIANGLE, "normals": [[0.0, 0.0, 0.0]] * 3, "faces": [[0, 1, 2]]},  # zero normals
    {"vertices": TRIANGLE, "normals": [[0.0, 0.0, 1.0]], "faces": [[0, 1, 2]]},
    {"vertices": [[0.0, 0.0]], "faces": [[0, 0, 0]]},
    {"vertices": TRIANGLE},
    {"primitive": "sphere", "subdivisions": 21},
    {"primitive": "cylinder", "strips": 2**40},
    {"primitive": "torus", "major_sections": 10**5, "minor_sections": 10**5},
    {"primitive": "box", "extents": [1.0, 0.0, 1.0]},
]


@pytest.mark.parametrize("mesh", MESHES, ids=[f"mesh{k}" for k in range(len(MESHES))])
def test_broken_inline_meshes(mesh):
    """Empty meshes, faces out of range or of the wrong length, degenerate triangles, zero
    normals, primitives too large to build: a clean error, or a scene that renders."""
    data = {
        "camera": {"width": 8, "height": 8, "eye": [0.3, 0.3, 5.0], "center": [0.3, 0.3, 0.0]},
        "objects": [{"mesh": mesh, "normalize": True}],
    }
    try:
        scene = phongfit.load_scene(data)
    except phongfit.SceneError as error:
        check_error(error, "the scene")
        assert error.key.startswith("objects[0].mesh")
        return
    check_result(scene)
    image = phongfit.render(scene)
    assert np.all(np.isfinite(image)) and image.min() >= 0 and image.max() <= 1


@fuzz(60)
@given(
    vertices=st.integers(0, 5),
    faces=st.lists(st.lists(st.integers(-2, 6), min_size=2, max_size=4), max_size=4),
    data=st.data(),
)
def random_mesh_case(vertices, faces, data):
    coordinates = data.draw(
        st.lists(
            st.lists(st.sampled_from([0.0, 1.0, -1.0, 0.5]), min_size=3, max_size=3),
            min_size=vertices,
            max_size=vertices,
        )
    )
    mesh = {"vertices": coordinates, "faces": faces}
    try:
        scene = phongfit.load_scene({"objects": [{"mesh": mesh}]})
    except phongfit.SceneError as error:
        check_error(error, "the scene")
        RANDOM_MESHES("clean errors")
        return
    assert all(len(f) == 3 and 0 <= min(f) and max(f) < vertices for f in faces)
    check_result(scene)
    RANDOM_MESHES("results")


RANDOM_MESHES = Tally("random inline meshes")


def test_random_inline_meshes():
    """Hypothesis: random vertex counts and faces (out of range, negative, short, long,
    repeated indices): a result only when every face is three valid indices."""
    random_mesh_case()
    RANDOM_MESHES.report(50)
    assert RANDOM_MESHES.counts["results"] > 0


MESH_FILES = {
    "empty.ply": b"",
    "junk.ply": bytes(range(256)) * 4,
    "header.ply": b"ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\nproperty float x\n"
    b"property float y\nproperty float z\nend_header\n\x00\x00",
    "text.obj": b"v 1 2\nf 1 2 3 4 5\nf x y z\n",
    "faces_out_of_range.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n",
    "points.off": b"OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n",
    "truncated.stl": b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\n",
    "binary.glb": b"glTF\x02\x00\x00\x00\xff\xff\xff\x7f",
    "pickle.npy": pickle.dumps({"vertices": [[0, 0, 0]]}),
    "archive.zip": b"PK\x03\x04" + b"\x00" * 26,
    "mesh.py": b"import os\nos.remove('x')\n",
    "folder.obj/": b"",
}


@pytest.mark.parametrize("name", list(MESH_FILES))
def test_mesh_files_that_do_not_parse(name, tmp_path):
    """Mesh files that are empty, junk, truncated, claim a trillion vertices, hold no triangles,
    or are no mesh format at all (a pickle, an archive, a script): one line naming the scene
    file, the key and the mesh file."""
    path = tmp_path / name.rstrip("/")
    path.mkdir() if name.endswith("/") else path.write_bytes(MESH_FILES[name])
    scene = tmp_path / "scene.toml"
    scene.write_text(f'[[objects]]\nmesh = "{path.name}"\n')
    with pytest.raises(phongfit.SceneError) as caught:
        phongfit.load_scene(scene)
    check_error(caught.value, str(scene))
    assert caught.value.key == "objects[0].mesh" and str(path) in caught.value.message


# -- target images and the CLI -----------------------------------------------------------------


def cli(capsys, *args) -> tuple[int, str, str]:
    """`phongfit ARGS` in this process: (exit status, stdout, stderr)."""
    status = internals.main([str(a) for a in args])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def refused(capsys, *args) -> str:
    """The one line `phongfit ARGS` refuses with, exit status 2, no traceback."""
    status, _, err = cli(capsys, *args)
    assert status == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    return err.strip()


SHININESS = "objects.cylinder.material.shininess"


@pytest.fixture(scope="module")
def small_fit(tmp_path_factory):
    """The ShadedCylinder at 24x24 and a float target of it with shininess 25."""
    folder = tmp_path_factory.mktemp("fit")
    data = small(load(DEFAULT))
    data["camera"].update(width=24, height=24)
    scene = folder / "scene.json"
    scene.write_text(json.dumps(data))
    _, render_fn = phongfit.parametrize(phongfit.load_scene(scene), [SHININESS])
    target = phongfit.write_image(folder / "target.exr", np.asarray(render_fn({SHININESS: np.float32(25.0)})))
    return scene, target


def write_raw(path: pathlib.Path, pixels: np.ndarray, pixel_type=None) -> pathlib.Path:
    """An image as OpenImageIO writes it, past write_image (which takes 3 or 4 channels in [0, 1])."""
    import OpenImageIO as oiio

    out = oiio.ImageOutput.create(str(path))
    height, width, channels = pixels.shape
    assert out.open(str(path), oiio.ImageSpec(width, height, channels, pixel_type or oiio.FLOAT))
    assert out.write_image(np.ascontiguousarray(pixels, np.float32)) and out.close()
    return path


def bad_images(folder: pathlib.Path, good: pathlib.Path) -> dict[str, pathlib.Path]:
    image = phongfit.read_image(good)
    made = {
        name: write_raw(folder / name, pixels)
        for name, pixels in {
            "small.exr": image[:12],
            "one_channel.exr": image[..., :1],
            "two_channels.tif": image[..., :2],
            "nan.exr": np.where(np.arange(24)[:, None, None] == 3, np.nan, image),
        }.items()
    }
    png = phongfit.write_image(folder / "good.png", image)
    raw = png.read_bytes()
    for name, content in {
        "truncated.png": raw[: len(raw) // 2],
        "header_only.png": raw[:40],
        "empty.png": b"",
        "junk.png": bytes(range(256)) * 8,
        "junk.exr": b"v/1\x01" + b"\x00" * 100,
        "text.tif": b"II*\x00hello",
    }.items():
        made[name] = folder / name
        made[name].write_bytes(content)
    made["missing.png"] = folder / "missing.png"
    made["folder.png"] = folder / "folder.png"
    made["folder.png"].mkdir(exist_ok=True)
    return made


def test_bad_target_images(small_fit, tmp_path, capsys):
    """Targets of the wrong size or channel count, with NaN pixels, corrupt, truncated, empty,
    missing or a folder: `phongfit fit` exits 2 with one line naming the image, before any
    solve, and writes nothing."""
    scene, target = small_fit
    made = bad_images(tmp_path, target)
    tally = Tally("bad target images")
    for image in made.values():
        line = refused(capsys, "fit", scene, "--target", image, "--free", SHININESS, "-o", tmp_path / "out.toml")
        assert str(image) in line, line
        assert not (tmp_path / "out.toml").exists()
        tally("clean errors")
    tally.report(len(made))


def test_target_arrays_of_integers_are_read_as_image_files_are(small_fit, tmp_path):
    """A uint8 array is k/255, as its PNG is read, and fits as that PNG does (8-bit); other
    integer or boolean arrays are refused, naming their dtype."""
    scene, target = small_fit
    png = phongfit.write_image(tmp_path / "target.png", phongfit.read_image(target))
    pixels = (phongfit.read_image(png) * 255).round().astype(np.uint8)
    as_array, as_file = (phongfit.fit(scene, t, [SHININESS]) for t in (pixels, png))
    assert as_array.eight_bit and as_file.eight_bit
    assert as_array.values[SHININESS] == pytest.approx(as_file.values[SHININESS], rel=1e-6)
    assert as_array.values[SHININESS] == pytest.approx(25.0, rel=1e-2)
    for wrong in (pixels.astype(np.int32), pixels > 0):
        with pytest.raises(phongfit.ArgumentError, match=f"target: .*uint8 or uint16; got ndarray of {wrong.dtype}"):
            phongfit.fit(scene, wrong, [SHININESS])


# -- size caps ---------------------------------------------------------------------------------


def test_size_caps_name_the_key_and_the_variable(monkeypatch, tmp_path):
    """Cameras, inline meshes, primitives, mesh files and target images over the caps are refused
    before anything is allocated, naming the key, the cap and the variable that raises it; the
    default caps let a 1024² image and a million-vertex mesh through."""
    big = phongfit.load_scene(
        {"camera": {"width": 1024, "height": 1024}, "objects": [{"mesh": {"primitive": "cylinder", "strips": 500_000}}]}
    )
    assert len(big.objects[0].mesh.vertices) == 1_000_000
    cases = {
        "camera.width": {"camera": {"width": 65536, "height": 65536}},
        "objects[0].mesh": {
            "objects": [{"mesh": {"primitive": "torus", "major_sections": 10**5, "minor_sections": 10**5}}]
        },
    }
    for key, data in cases.items():
        with pytest.raises(phongfit.SceneError, match="over the limit of") as caught:
            phongfit.load_scene(data)
        assert caught.value.key == key and "PHONGFIT_MAX_" in caught.value.message
    monkeypatch.setenv("PHONGFIT_MAX_PIXELS", "63")
    monkeypatch.setenv("PHONGFIT_MAX_VERTICES", "3")
    monkeypatch.setenv("PHONGFIT_MAX_FACES", "1")
    lowered = {
        "camera.width": (
            {"camera": {"width": 8, "height": 8}},
            "64 pixels, over the limit of 63 (set PHONGFIT_MAX_PIXELS",
        ),
        "objects[0].mesh.vertices": (
            {"objects": [{"mesh": {"vertices": [[0, 0, 0]] * 4, "faces": []}}]},
            "4 rows, over the limit of 3",
        ),
        "objects[0].mesh.faces": (
            {"objects": [{"mesh": {"vertices": TRIANGLE, "faces": [[0, 1, 2]] * 2}}]},
            "2 rows, over the limit of 1",
        ),
        "objects[0].mesh": (
            {"objects": [{"mesh": {"primitive": "box"}}]},
            "8 vertices, over the limit of 3 (set PHONGFIT_MAX_VERTICES",
        ),
    }
    for key, (data, message) in lowered.items():
        with pytest.raises(phongfit.SceneError) as caught:
            phongfit.load_scene({"camera": {"width": 4, "height": 4}, **data})
        assert caught.value.key == key and message in caught.value.message, caught.value
    image = phongfit.write_image(tmp_path / "t.exr", np.zeros((8, 8, 4)))
    with pytest.raises(phongfit.SceneError, match=r"t\.exr: 8x8 is 64 pixels, over the limit of 63"):
        phongfit.read_image(image)
    import trimesh

    trimesh.creation.box().export(tmp_path / "box.ply")
    (tmp_path / "s.toml").write_text('[camera]\nwidth = 4\nheight = 4\n[[objects]]\nmesh = "box.ply"\n')
    with pytest.raises(
        phongfit.SceneError, match=r"mesh file '.*box\.ply': the mesh has 8 vertices, over the limit of 3"
    ):
        phongfit.load_scene(tmp_path / "s.toml")
    monkeypatch.setenv("PHONGFIT_MAX_PIXELS", "lots")
    with pytest.raises(
        phongfit.SceneError, match="PHONGFIT_MAX_PIXELS: must be a whole number of at least 1; got 'lots'"
    ):
        phongfit.load_scene({})


# -- a scene file is data ----------------------------------------------------------------------


def test_a_scene_file_is_data(monkeypatch, tmp_path):
    """Nothing in a scene is executed or unpickled (pickle and numpy's loader raise if called),
    strings that look like code stay strings or are refused, and mesh paths resolve against the
    scene file's folder, not the working folder."""
    import trimesh

    (tmp_path / "scenes" / "meshes").mkdir(parents=True)
    trimesh.creation.icosphere(1).export(tmp_path / "scenes" / "meshes" / "ball.ply")
    trimesh.creation.box().export(tmp_path / "ball.ply")  # what a cwd-relative reading would find
    scene = tmp_path / "scenes" / "s.toml"
    scene.write_text(
        '[camera]\nwidth = 4\nheight = 4\n[[objects]]\nname = "__import__(\'os\')"\nmesh = "meshes/ball.ply"\n'
    )
    bad = tmp_path / "scenes" / "bad.toml"
    bad.write_text("[[objects]]\nmesh = { primitive = \"__import__('os').system('touch pwned')\" }\n")
    (tmp_path / "scenes" / "meshes" / "ball.npy").write_bytes(pickle.dumps([1, 2, 3]))
    pickled = tmp_path / "scenes" / "pickled.toml"
    pickled.write_text('[[objects]]\nmesh = "meshes/ball.npy"\n')

    def forbidden(*args, **kw):
        raise AssertionError("a scene file must not unpickle or np.load anything")

    for module, name in ((pickle, "load"), (pickle, "loads"), (np, "load")):
        monkeypatch.setattr(module, name, forbidden)
    monkeypatch.chdir(tmp_path)
    loaded = phongfit.load_scene(pathlib.Path("scenes") / "s.toml")
    assert len(loaded.objects[0].mesh.vertices) == 42 and loaded.objects[0].name.startswith("__import__")
    with pytest.raises(phongfit.SceneError, match="mesh.primitive: must be one of"):
        phongfit.load_scene(bad)
    with pytest.raises(phongfit.SceneError, match="not a mesh format read here"):
        phongfit.load_scene(pickled)
    assert not (tmp_path / "pwned").exists() and not (tmp_path / "scenes" / "pwned").exists()


# -- outputs are never lost or corrupted -------------------------------------------------------

FIT_ARGS = ("--free", SHININESS, "--solver", "gauss-newton", "--starts", "1", "--max-steps", "2")
TIMINGS = ("compile_time", "run_time")


@pytest.fixture(scope="module")
def unconverged(small_fit):
    """A fit stopped by its step limit (2 steps), as the CLI runs it with --plot."""
    scene, target = small_fit
    return phongfit.fit(
        phongfit.load_scene(scene), target, [SHININESS], "gauss-newton", starts=1, max_steps=2, history=True
    )


def folder_state(folder: pathlib.Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def test_existing_outputs_and_inputs_are_never_replaced(small_fit, tmp_path, capsys):
    """Without --force an existing output is refused (exit 2, the old file intact); an output
    that is an input is refused even with --force."""
    scene, target = small_fit
    for suffix, args in (
        (".png", ("render", scene, "-o")),
        (".toml", ("fit", scene, "--target", target, *FIT_ARGS, "-o")),
        (".json", ("fit", scene, "--target", target, *FIT_ARGS, "--report")),
        (".png", ("fit", scene, "--target", target, *FIT_ARGS, "--plot")),
        (".exr", ("fit", scene, "--target", target, *FIT_ARGS, "--render")),
    ):
        old = tmp_path / f"old{suffix}"
        old.write_bytes(b"old")
        assert "exists; pass --force" in refused(capsys, *args, old)
        assert old.read_bytes() == b"old"
    before = folder_state(scene.parent)
    for args in (
        ("render", scene, "-o", scene, "--force"),
        ("fit", scene, "--target", target, *FIT_ARGS, "-o", scene, "--force"),
        ("fit", scene, "--target", target, *FIT_ARGS, "--report", target, "--force"),
    ):
        assert "input" in refused(capsys, *args)
    assert folder_state(scene.parent) == before
    (tmp_path / "scenes").mkdir()
    view = tmp_path / "scenes" / "two_spheres_two_lights.toml"
    view.write_text(small_text(ROOT / "fitting" / "scenes" / view.name))
    problem = tmp_path / "two_objects_two_lights.toml"
    problem.write_text((ROOT / "fitting" / problem.name).read_text())
    before = view.read_bytes()
    assert "is an input" in refused(capsys, "fit", problem, "-o", view, "--force")  # a problem's view
    assert "name the same file" in refused(
        capsys, "fit", problem, "-o", tmp_path / "a.json", "--report", tmp_path / "a.json"
    )
    assert "name the same file" in refused(
        capsys, "sensitivity", scene, "-o", tmp_path / "a.json", "--json", tmp_path / "a.json"
    )
    assert "is an input" in refused(capsys, "sensitivity", scene, "-o", tmp_path / "b.png", "--json", scene, "--force")
    assert view.read_bytes() == before and not (tmp_path / "a.json").exists()


def failing_midway(monkeypatch, writer: str, error: type[BaseException] = OSError, after: int = 0):
    """Make `writer` write part of its temporary file and raise `error` (after `after` calls
    that succeed)."""
    import matplotlib.figure
    import OpenImageIO as oiio

    calls = []

    def partial(path, original, *args, **kw):
        calls.append(path)
        if len(calls) <= after:
            return original(path, *args, **kw)
        pathlib.Path(path).write_bytes(b"half a fi")
        raise error("the disk filled up")

    if writer == "text":
        original = pathlib.Path.write_text
        monkeypatch.setattr(pathlib.Path, "write_text", lambda self, *a, **k: partial(self, original, *a, **k))
    elif writer == "plot":
        original = matplotlib.figure.Figure.savefig
        monkeypatch.setattr(
            matplotlib.figure.Figure,
            "savefig",
            lambda self, path, *a, **k: partial(path, lambda p, *a, **k: original(self, p, *a, **k), *a, **k),
        )
    else:

        def write_image(self, pixels):
            raise error("the disk filled up")

        monkeypatch.setattr(oiio.ImageOutput, "write_image", write_image)


@pytest.mark.parametrize("writer", ["png", "exr", "fitted.toml", "fitted.json", "report.json", "plot.png"])
def test_a_writer_failing_midway_leaves_the_old_file(writer, unconverged, small_fit, tmp_path, monkeypatch):
    """Every writer (write_image, save_scene, atomic_write_text, FitResult.plot) writes to a temporary
    file beside its output and renames it into place: failing mid-way, it leaves the old file
    as it was and no temporary file."""
    from phongfit.internals import atomic_write_text

    name = writer if "." in writer else f"image.{writer}"
    path = tmp_path / name
    path.write_bytes(b"the old file")
    write = {
        "png": lambda: phongfit.write_image(path, np.zeros((4, 4, 4)), force=True),
        "exr": lambda: phongfit.write_image(path, np.zeros((4, 4, 4)), force=True),
        "fitted.toml": lambda: phongfit.save_scene(unconverged.scene, path, force=True),
        "fitted.json": lambda: phongfit.save_scene(unconverged.scene, path, force=True),
        "report.json": lambda: atomic_write_text(path, "{}", force=True),
        "plot.png": lambda: unconverged.plot(path, small_fit[1], force=True),
    }[writer]
    failing_midway(monkeypatch, {"png": "image", "exr": "image", "plot.png": "plot"}.get(writer, "text"))
    with pytest.raises(OSError, match="the disk filled up"):
        write()
    assert folder_state(tmp_path) == {name: b"the old file"}
    monkeypatch.undo()
    write()
    assert path.read_bytes() != b"the old file" and len(folder_state(tmp_path)) == 1


def test_ctrl_c_writes_nothing_partial_and_says_so(unconverged, small_fit, tmp_path, monkeypatch, capsys):
    """KeyboardInterrupt during the solve, or while the first output is being written: exit 130,
    no output and no temporary file, "nothing was written"; during the last output: the outputs
    already renamed into place are whole, and the message names them."""
    scene, target = small_fit
    outputs = ("-o", tmp_path / "fitted.toml", "--report", tmp_path / "report.json", "--write-unconverged")

    def interrupted(*args, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(phongfit, "fit", interrupted)
    status, _, err = cli(capsys, "fit", scene, "--target", target, *FIT_ARGS, *outputs)
    assert (status, err) == (130, "phongfit fit: interrupted; nothing was written\n")
    assert folder_state(tmp_path) == {}
    monkeypatch.setattr(phongfit, "fit", lambda *args, **kw: unconverged)
    failing_midway(monkeypatch, "text", KeyboardInterrupt)
    status, _, err = cli(capsys, "fit", scene, "--target", target, *FIT_ARGS, *outputs)
    assert (status, err) == (130, "phongfit fit: interrupted; nothing was written\n")
    assert folder_state(tmp_path) == {}
    monkeypatch.undo()
    monkeypatch.setattr(phongfit, "fit", lambda *args, **kw: unconverged)
    failing_midway(monkeypatch, "text", KeyboardInterrupt, after=1)
    status, _, err = cli(capsys, "fit", scene, "--target", target, *FIT_ARGS, *outputs)
    assert (status, err) == (130, f"phongfit fit: interrupted; wrote only {tmp_path / 'fitted.toml'}, each whole\n")
    assert list(folder_state(tmp_path)) == ["fitted.toml"]
    monkeypatch.undo()
    written = phongfit.load_scene(tmp_path / "fitted.toml").objects[0].material.shininess
    assert np.float32(written) == unconverged.values[SHININESS]  # the shortest decimal of the float32


def test_an_unconverged_fit_says_why_and_writes_only_when_asked(unconverged, small_fit, tmp_path, capsys):
    """A fit stopped by its step limit says so in words; the CLI exits 1 and writes its outputs
    only with --write-unconverged."""
    assert not unconverged.converged and "max_steps" in unconverged.message
    assert "NOT converged in 2 steps" in unconverged.report()
    scene, target = small_fit
    outputs = ("-o", tmp_path / "fitted.toml", "--report", tmp_path / "report.json", "--plot", tmp_path / "plot.png")
    status, _, err = cli(capsys, "fit", scene, "--target", target, *FIT_ARGS, *outputs)
    assert (
        status == 1 and f"not converged ({unconverged.message}): wrote nothing" in err and "--write-unconverged" in err
    )
    assert folder_state(tmp_path) == {}
    status, _, err = cli(capsys, "fit", scene, "--target", target, *FIT_ARGS, *outputs, "--write-unconverged")
    assert status == 1 and sorted(folder_state(tmp_path)) == ["fitted.toml", "plot.png", "report.json"]
    assert json.loads((tmp_path / "report.json").read_text())["converged"] is False


# -- determinism -------------------------------------------------------------------------------


def test_the_same_inputs_give_bit_identical_outputs(small_fit, unconverged, tmp_path, capsys):
    """`phongfit render` (PNG, EXR and TIFF) and `phongfit fit` (fitted scene, plot, and report
    without its timings) twice: the same bytes."""
    scene, target = small_fit
    runs = []
    for run in ("a", "b"):
        folder = tmp_path / run
        folder.mkdir()
        for suffix in (".png", ".exr", ".tif"):
            assert cli(capsys, "render", DEFAULT, "-o", folder / f"image{suffix}")[0] == 0
        status, _, _ = cli(
            capsys,
            "fit",
            scene,
            "--target",
            target,
            *FIT_ARGS,
            "-o",
            folder / "fitted.toml",
            "--report",
            folder / "report.json",
            "--plot",
            folder / "plot.png",
            "--write-unconverged",
        )
        assert status == 1
        report = json.loads((folder / "report.json").read_text())
        assert all(report.pop(k) >= 0 for k in TIMINGS)
        (folder / "report.json").write_text(json.dumps(report))
        runs.append(folder_state(folder))
    assert runs[0] == runs[1] and len(runs[0]) == 6
    assert json.loads(runs[0]["report.json"])["values"][SHININESS] == pytest.approx(
        float(unconverged.values[SHININESS])
    )


def test_wrong_value_at_every_key_of_the_fitting_problems(tmp_path):
    """Each value of each fitting problem replaced by each of JUNK: a clean error naming the
    problem file (or a view's scene file) and the key, or a problem with a true value for each
    free path."""
    tally = Tally("wrong values at every key of the fitting problems")
    seen = set()
    (tmp_path / "scenes").mkdir()
    for scene in SCENES[1:]:
        (tmp_path / "scenes" / scene.name).write_text(small_text(scene))
    for problem in PROBLEMS:
        data = load(problem)
        for path in paths(data):
            if path[0] in ("description",) or (path[0], path[-1]) in seen:
                continue
            seen.add((path[0], path[-1]))
            for value in JUNK[::2]:
                file = tmp_path / problem.name
                file.write_text(to_toml(replaced(data, path, value)))
                try:
                    loaded = phongfit.load_problem(file)
                except phongfit.SceneError as error:
                    check_error(error, error.source)
                    assert error.source == str(file) or error.source.startswith(str(tmp_path / "scenes")), error
                    tally("clean errors")
                    continue
                assert loaded.free and set(loaded.free) <= set(loaded.truth)
                tally("results")
    tally.report(len(seen) * len(JUNK[::2]) // 2)


def to_toml(data) -> str:
    """JUNK as TOML where TOML can hold it (no null, no integer past int64)."""

    def value(v):
        if v is None or (isinstance(v, int) and not isinstance(v, bool) and abs(v) >= 2**63):
            return '"unrepresentable"'
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(map(value, v)) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{json.dumps(k)} = {value(x)}" for k, x in v.items()) + " }"
        return repr(v)

    lines = []
    for key, item in data.items():
        if isinstance(item, list) and item and all(isinstance(x, dict) for x in item):
            for x in item:
                lines += [f"[[{key}]]", *(f"{json.dumps(k)} = {value(v)}" for k, v in x.items())]
        else:
            lines.append(f"{json.dumps(key)} = {value(item)}")
    return "\n".join(lines) + "\n"


def test_cli_render_on_broken_scene_files(tmp_path, capsys):
    """`phongfit render` in this process on the default scene cut at every 16th character and with
    every third of JUNK at each of its keys: where load_scene refuses, exit 2 with exactly its message
    on one line and no image; the first that loads renders (exit 0)."""
    text, data = DEFAULT.read_text(), small(load(DEFAULT))
    files = []
    for end in range(0, len(text), 16):
        files.append(tmp_path / f"cut{end}.toml")
        files[-1].write_text(text[:end])
    for k, (path, value) in enumerate((p, v) for p in paths(data) for v in JUNK[::3]):
        files.append(tmp_path / f"junk{k}.json")
        files[-1].write_text(json.dumps(replaced(data, path, value)))
    tally, out = Tally("phongfit render on broken scene files"), tmp_path / "out" / "image.png"
    out.parent.mkdir()
    for file in files:
        try:
            scene = phongfit.load_scene(file)
        except phongfit.SceneError as error:
            assert refused(capsys, "render", file, "-o", out) == f"phongfit render: error: {error}"
            assert not out.exists()
            tally("clean errors")
            continue
        if not tally.counts["results"] and scene.objects:  # (see the next test)
            assert cli(capsys, "render", file, "-o", out)[0] == 0 and out.exists()
            out.unlink()
            tally("results")
        else:
            tally("results of load_scene, not rendered")
    assert refused(capsys, "render", DEFAULT, "-o", tmp_path / "nowhere" / "x.png").endswith("nowhere does not exist")
    tally.report(len(files))


def test_a_scene_without_objects_renders_its_clear_colour():
    image = phongfit.render({"camera": {"width": 4, "height": 4, "clear_color": [0.1, 0.2, 0.3, 1.0]}})
    assert np.array_equal(image, np.broadcast_to(np.float32([0.1, 0.2, 0.3, 1.0]), (4, 4, 4)))


def test_a_16_bit_png_target_is_not_taken_as_8_bit(tmp_path):
    """Only values on the 1/255 grid are modelled as 8-bit rounding: a 16-bit PNG's are not."""
    import OpenImageIO as oiio

    scene = phongfit.load_scene({"camera": {"width": 4, "height": 4}})
    for pixel_type, eight_bit in ((oiio.UINT16, False), (oiio.UINT8, True)):
        path = write_raw(tmp_path / f"{pixel_type}.png", np.full((4, 4, 3), 0.3), pixel_type)
        assert internals.load_target(path, scene)[1] is eight_bit
    with pytest.raises(phongfit.ArgumentError, match="target: must be an image file or an"):
        internals.load_target([["a"]], scene)


@pytest.mark.parametrize(
    "option, value", [("--starts", "0"), ("--starts", "-2"), ("--max-steps", "0"), ("--max-steps", "1.5")]
)
def test_cli_counts_are_at_least_one(option, value, capsys):
    """A step limit or start count under 1 is refused by the parser (exit 2, usage and one line)."""
    with pytest.raises(SystemExit) as caught:
        internals.main(["fit", "scene.toml", "--free", SHININESS, option, value])
    err = capsys.readouterr().err
    assert caught.value.code == 2 and "Traceback" not in err
    assert (
        err.strip().splitlines()[-1]
        == f"phongfit fit: error: argument {option}: must be a whole number >= 1; got '{value}'"
    )
