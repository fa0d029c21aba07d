"""Batches of fits, as `phongfit fit-batch` runs them: a manifest (CSV or JSON Lines: a scene, a
target, and optionally a mask and a view's camera keys) read into rows; a results file (JSON
Lines, a row per fitted row) read for the rows it holds; and the rows fitted in chunks of one
scene and view by `fit_many`, each chunk one task, here or in a Dask worker process. Writing the
rows, and Dask's client, are the command's (`_cli/fit_batch.py`). Reading the manifest and the
results imports only the standard library."""

import collections
import csv
import dataclasses
import functools
import json
import os
import pathlib
import warnings

from ._errors import PhongfitError, SceneError

COLUMNS = ("scene", "target", "mask", "view")


@dataclasses.dataclass(frozen=True)
class Row:
    """A manifest row. `index` (from 0) and `target` as the manifest writes it are its key in the
    results; the file names are resolved against the manifest's folder; `mask` is a file, "alpha"
    or None; `view` the camera keys that change the scene's camera, or None."""

    index: int
    target: str
    scene_path: str
    target_path: str
    mask: str | None
    view: dict | None

    @property
    def key(self) -> tuple[int, str]:
        return (self.index, self.target)

    @property
    def structure(self) -> tuple[str, str]:
        """What the rows fitted together share: the scene file and the view."""
        return (self.scene_path, json.dumps(self.view, sort_keys=True))


def read_manifest(path: "str | os.PathLike") -> list[Row]:
    """The rows of a .csv manifest (a header row naming its columns) or a .jsonl one (an object
    per line), each checked; a SceneError naming the file and the line otherwise."""
    path = pathlib.Path(path)
    try:
        records = _csv_records(path) if path.suffix.lower() == ".csv" else _jsonl_records(path)
    except UnicodeDecodeError:
        raise SceneError(str(path), "", "is not UTF-8 text") from None
    rows = [_row(path, where, record, index) for index, (where, record) in enumerate(records)]
    if not rows:
        raise SceneError(str(path), "", "has no rows; give a scene and a target per row")
    return rows


def _csv_records(path: pathlib.Path) -> list[tuple[str, dict]]:
    with path.open(newline="", encoding="utf-8") as file:
        reader = csv.DictReader(file)
        try:
            _known(path, "line 1", reader.fieldnames or [])
            records = [(f"line {reader.line_num}", record) for record in reader]
        except csv.Error as error:
            raise SceneError(str(path), f"line {reader.line_num}", f"is not CSV ({error})") from None
    for where, record in records:
        if None in record:
            raise SceneError(str(path), where, "has more cells than the header has columns")
    return [(where, {k: v for k, v in record.items() if v}) for where, record in records]


def _jsonl_records(path: pathlib.Path) -> list[tuple[str, dict]]:
    lines = enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
    return [(f"line {n}", _json_object(path, f"line {n}", line)) for n, line in lines if line.strip()]


def _json_object(path: pathlib.Path, where: str, text: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as error:
        raise SceneError(str(path), where, f"is not JSON ({error.msg} at column {error.colno})") from None
    if not isinstance(value, dict):
        raise SceneError(str(path), where, f"must be a JSON object; got {type(value).__name__}")
    return value


def _known(path: pathlib.Path, where: str, columns) -> None:
    for column in columns:
        if column not in COLUMNS:
            raise SceneError(str(path), where, f"unknown column {column!r}; the columns are {', '.join(COLUMNS)}")


def _row(path: pathlib.Path, where: str, record: dict, index: int) -> Row:
    _known(path, where, record)
    for column in ("scene", "target"):
        if not isinstance(record.get(column), str) or not record[column]:
            raise SceneError(str(path), f"{where}: {column}", "is required: a file name, relative to the manifest")
    mask, view = record.get("mask"), record.get("view")
    if mask is not None and not isinstance(mask, str):
        raise SceneError(str(path), f"{where}: mask", 'must be an image file or "alpha"')
    if isinstance(view, str):  # a CSV cell
        view = _json_object(path, f"{where}: view", view)
    if view is not None and not isinstance(view, dict):
        raise SceneError(str(path), f"{where}: view", 'must be an object of camera keys, e.g. {"eye": [0, 0, 10]}')
    base = path.resolve().parent  # an absolute name stays as it is
    named = lambda name: str(base / name)
    mask = mask if mask in (None, "alpha") else named(mask)
    return Row(index, record["target"], named(record["scene"]), named(record["target"]), mask, view)


def done_rows(path: "str | os.PathLike") -> set[tuple[int, str]]:
    """The keys of the rows a results file holds (none when it does not exist). A last line
    without its newline is a row whose write was cut off: it is not counted, and `cut_incomplete`
    removes it before the command appends."""
    path = pathlib.Path(path)
    if not path.exists():
        return set()
    keys = set()
    for number, line in enumerate(path.read_bytes().split(b"\n")[:-1], 1):
        try:
            row = json.loads(line)
            key = (row["row"], row["target"])
        except (ValueError, KeyError, TypeError):
            key = None
        if key is None or not isinstance(key[0], int) or not isinstance(key[1], str):
            raise SceneError(str(path), f"line {number}", "is not a row of phongfit fit-batch's results")
        keys.add(key)
    return keys


def cut_incomplete(path: pathlib.Path) -> bool:
    """Remove a last line without its newline (a write cut off); whether there was one."""
    if not path.exists():
        return False
    data = path.read_bytes()
    if not data or data.endswith(b"\n"):
        return False
    os.truncate(path, data.rfind(b"\n") + 1)
    return True


def chunks(rows: list[Row], size: int) -> list[list[Row]]:
    """The rows in chunks of at most `size`, each of one scene and view, in the manifest's order."""
    groups = collections.defaultdict(list)
    for row in rows:
        groups[row.structure].append(row)
    parts = [group[k : k + size] for group in groups.values() for k in range(0, len(group), size)]
    return sorted(parts, key=lambda part: part[0].index)


def fit_chunk(rows: list[Row], free: list[str], options: dict, size: int) -> list[dict]:
    """A result row (or an error row) for each of `rows`, of one scene and view, fitted together
    by `fit_many`, padded to `size` fits by repeating the last, so that every chunk of a
    structure runs the same compiled programs: one compile per process, not per chunk."""
    _enable_compilation_cache()
    from ._fit import fit_many

    try:
        scene = scene_of(rows[0])
    except (PhongfitError, OSError) as error:
        return [error_row(row, error) for row in rows]
    written, said = {}, {}
    for row in rows:
        try:
            said[row.key] = _readable(row, scene, options.get("encoding", "linear"), options.get("lossy", False))
        except (PhongfitError, OSError) as error:
            written[row.key] = error_row(row, error)
    good = [row for row in rows if row.key not in written]
    if good:
        padded = good + good[-1:] * (size - len(good))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # each row's own were kept by _readable
                results = fit_many(
                    scene, [r.target_path for r in padded], free, masks=[r.mask for r in padded], **options
                )
        except PhongfitError as error:  # what this scene cannot be fitted for, e.g. a free path only fit searches
            return [written.get(row.key) or error_row(row, error) for row in rows]
        written.update({row.key: _result_row(row, result, said[row.key]) for row, result in zip(good, results)})
    return [written[row.key] for row in rows]


@functools.cache
def _enable_compilation_cache() -> None:
    """A worker process keeps what it compiles in JAX's persistent cache, as the command does."""
    from ._compilation_cache import enable_compilation_cache

    enable_compilation_cache()


def scene_of(row: Row):
    """The scene `row` is fitted in: its scene file seen through its view."""
    from ._scene import load_scene, with_camera

    scene = load_scene(row.scene_path)
    return scene if row.view is None else with_camera(scene, row.view, f"{row.scene_path} (view)")


def _readable(row: Row, scene, encoding: str, lossy: bool) -> list[str]:
    """Read `row`'s target and mask as the fit will (raising what it would); the warnings."""
    from ._target import load_mask, read_target

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        image, _ = read_target(row.target_path, scene, encoding, lossy)
        if row.mask is not None:
            load_mask(row.mask, row.target_path, image)
    return [str(w.message) for w in caught]


def _key(row: Row) -> dict:
    return {"row": row.index, "target": row.target, "scene": row.scene_path}


def error_row(row: Row, error: Exception) -> dict:
    """The results row that says why `row` was not fitted."""
    return {**_key(row), "error": str(error)}


def _result_row(row: Row, result, said: list[str]) -> dict:
    from ._plain import plain

    return {
        **_key(row),
        "values": plain(result.values),
        "stderr": plain(result.stderr),
        "converged": result.converged,
        "cost": plain(result.cost),
        "time": result.run_time,
        "compile_time": result.compile_time,
        "steps": result.num_steps,
        "message": result.message,
        **({"outliers": plain(result.outliers)} if result.outliers is not None and result.outliers.regions else {}),
        **({"warnings": said} if said else {}),
    }
