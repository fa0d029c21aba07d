"""What the command checks before any work, so that a mistake in a file name costs nothing: each
input is a readable, non-empty file its reader takes, and each output a new file (or --force)
of a format its writer takes, in a folder that exists and can be written; a batch's manifest is
read, and its results file, appended to rather than replaced, read if it exists; fit's targets
are lossless and its masks fit them. It imports only the standard library, and OpenImageIO
(through `_io`) where an image is named."""

import argparse
import os
import pathlib
from collections.abc import Sequence

from .._errors import ArgumentError, SceneError

# kind: the suffixes its reader and writer take ("image": `_io.FORMATS` to write, whatever
# OpenImageIO reads to read); a plot is a matplotlib figure written as PNG
SUFFIXES = {
    "scene": (".toml", ".json"),
    "json": (".json",),
    "plot": (".png",),
    "manifest": (".csv", ".jsonl"),
    "results": (".jsonl",),
}
# kinds whose file is appended to, not replaced: an existing one is read (and its rows checked)
APPENDED = ("results",)


def _suffixes(kind: str) -> tuple[str, ...]:
    if kind == "image":
        from .._io import FORMATS

        return tuple(FORMATS)
    return SUFFIXES[kind]


def check(inputs: list[tuple[str, str]], outputs: list[tuple[str, str]], force: bool) -> None:
    """Raise, in one line that names the file, for the first input or output that the work
    would fail on.

    **Arguments:**

    - `inputs`, `outputs`: (path, kind) pairs; a kind is a key of `SUFFIXES` or "image".
    - `force`: whether an existing output may be replaced.
    """
    for path, kind in inputs:
        _input(path, kind)
    paths = [pathlib.Path(path) for path, _ in outputs]
    resolved = [p.resolve() for p in paths]
    if twice := [str(p) for p, r in zip(paths, resolved) if resolved.count(r) > 1]:
        raise FileExistsError(f"{', '.join(twice)}: name the same file; choose one file each")
    read = {pathlib.Path(path).resolve() for path, _ in inputs}
    for (path, kind), resolved_path in zip(outputs, resolved):
        if resolved_path in read:
            raise FileExistsError(f"{path}: is an input; choose another output")
        _output(pathlib.Path(path), kind, force)


def _input(name: str, kind: str) -> None:
    path = pathlib.Path(name)
    if not path.exists():
        raise FileNotFoundError(f"{name}: no such file")
    if not path.is_file():
        raise IsADirectoryError(f"{name}: is not a file")
    if not os.access(path, os.R_OK):
        raise PermissionError(f"{name}: cannot be read (permission denied)")
    if kind != "image" and path.suffix.lower() not in _suffixes(kind):
        raise SceneError(name, "", f"cannot read {path.suffix or 'a file without a suffix'}; use {_or(kind)}")
    if path.stat().st_size == 0:
        raise SceneError(name, "", "the file is empty")
    if kind == "image":
        from .._io import open_image

        open_image(name).close()
    if kind == "manifest":
        from .._batch import read_manifest

        read_manifest(path)


def _output(path: pathlib.Path, kind: str, force: bool) -> None:
    if path.suffix.lower() not in _suffixes(kind):
        raise SceneError(str(path), "", f"cannot write {path.suffix or 'a file without a suffix'}; use {_or(kind)}")
    folder = path.parent
    if not folder.exists():
        raise FileNotFoundError(f"{path}: the folder {folder} does not exist")
    if not folder.is_dir():
        raise NotADirectoryError(f"{path}: {folder} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise PermissionError(f"{path}: the folder {folder} cannot be written (permission denied)")
    if path.is_dir():
        raise IsADirectoryError(f"{path}: is a folder")
    if kind in APPENDED and path.is_file():
        if not os.access(path, os.R_OK | os.W_OK):
            raise PermissionError(f"{path}: cannot be read and appended to (permission denied)")
        from .._batch import done_rows

        done_rows(path)
    elif path.exists() and not force:
        raise FileExistsError(f"{path}: exists; pass --force to replace it")


def _or(kind: str) -> str:
    *rest, last = _suffixes(kind)
    return f"{', '.join(rest)} or {last}" if rest else last


def check_files(args: argparse.Namespace, more_inputs: Sequence[tuple[str, str]] = ()) -> None:
    """`check` the files the options name (the command's `inputs` and `outputs`, option: kind),
    and `more_inputs`."""

    def named(kinds: dict[str, str]) -> list[tuple[str, str]]:
        values = {option: getattr(args, option) for option in kinds}
        return [
            (str(path), kind)
            for option, kind in kinds.items()
            for path in (values[option] if isinstance(values[option], list) else [values[option]])
            if path
        ]

    check([*named(args.inputs), *more_inputs], named(args.outputs), getattr(args, "force", False))


def check_targets(targets: list[str], masks: list[str], lossy: bool = False) -> None:
    """Refuse a lossy target (but a JPEG with --lossy), and a --mask that is not an image of its
    target's size (or 'alpha' for a target without one), or not one per target."""
    from .._io import lossless_header, read_header

    if masks and len(masks) != len(targets):
        raise ArgumentError(
            "mask", "", f"{len(masks)} masks for {len(targets)} targets; give one per --target, in order"
        )
    for target, mask in zip(targets, masks or [None] * len(targets)):
        header = lossless_header(target, lossy)
        if mask == "alpha" and header.alpha < 0:
            raise ArgumentError("mask", "alpha", f"{target} has no alpha channel")
        if mask not in (None, "alpha"):
            size = read_header(mask)
            if (size.width, size.height) != (header.width, header.height):
                raise SceneError(
                    mask, "", f"is {size.width}x{size.height}; its target {target} is {header.width}x{header.height}"
                )
