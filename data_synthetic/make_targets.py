"""Synthesise target renders; deterministic (same inputs, same bits).

- OUT_DIR/shaded_cylinder/: the built-in ShadedCylinder with one known change each, as
  NAME.exr (float) and NAME.png (8-bit), and manifest.json naming the changes (dotted
  scene-file paths, lists indexed by position).
- OUT_DIR/problems/: each fitting problem in fitting/ rendered at its true values: NAME.exr,
  NAME.png, and NAME_noisy.png (Gaussian noise of σ = 0.01, seed 0, before 8-bit rounding).
  A view that names a target file of its own is left out: foreign/'s Mitsuba render is
  make_foreign.py's.

Run: python data_synthetic/make_targets.py [OUT_DIR] [--force]   (OUT_DIR: data_synthetic/)
"""

import json
import pathlib
import sys
import tomllib

import phongfit

TARGETS = {
    "base": {},
    "light_moved": {"lights.0.position": [-30.0, 60.0, 40.0, 1.0]},
    "broad_highlight": {"objects.0.material.shininess": 4.0},
    "light_moved_shininess_25": {"lights.0.position": [40.0, 80.0, 50.0, 1.0], "objects.0.material.shininess": 25.0},
    "blue_specular": {"objects.0.material.specular": [0.3, 0.5, 1.0, 1.0]},
}


def base_data() -> dict:
    path = pathlib.Path(phongfit.__file__).parent / "scenes" / "shaded_cylinder.toml"
    return tomllib.loads(path.read_text())


def with_changes(data: dict, changes: dict) -> dict:
    """A copy of scene data with each dotted path (lists indexed by position) set."""
    data = json.loads(json.dumps(data))
    for path, value in changes.items():
        *parents, leaf = path.split(".")
        node = data
        for key in parents:
            node = node[int(key)] if isinstance(node, list) else node[key]
        node[leaf] = value
    return data


HERE = pathlib.Path(__file__).resolve().parent
NOISE = 0.01


def problem_targets(out: pathlib.Path, force: bool) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for path in sorted((HERE.parent / "fitting").glob("*.toml")):
        problem = phongfit.load_problem(path)
        rendered = [k for k, (_, target) in enumerate(problem.views) if target is None]  # the rest: files
        if not rendered:
            continue
        for suffix, kw in ((".exr", {}), (".png", {}), ("_noisy.png", {"noise": NOISE, "seed": 0})):
            images = problem.targets(**kw)
            for k in rendered:
                view = f"_view{k}" if len(problem.views) > 1 else ""
                phongfit.write_image(out / f"{problem.name}{view}{suffix}", images[k], force=force)
        print(f"wrote {out / problem.name}.exr, .png and _noisy.png")


def main(argv: list[str]) -> None:
    force = "--force" in argv
    arguments = [a for a in argv if a != "--force"]
    root = pathlib.Path(arguments[0]) if arguments else HERE
    problem_targets(root / "problems", force)
    out = root / "shaded_cylinder"
    out.mkdir(parents=True, exist_ok=True)
    for name, changes in TARGETS.items():
        image = phongfit.render(phongfit.load_scene(with_changes(base_data(), changes)))
        for suffix in (".exr", ".png"):
            phongfit.write_image(out / f"{name}{suffix}", image, force=force)
        print(f"wrote {out / name}.exr and .png")
    manifest = out / "manifest.json"
    if manifest.exists() and not force:
        raise FileExistsError(f"{manifest}: exists; pass --force to replace it")
    manifest.write_text(json.dumps({"scene": "phongfit.default_scene()", "targets": TARGETS}, indent=2) + "\n")


if __name__ == "__main__":
    try:
        main(sys.argv[1:])
    except FileExistsError as error:
        sys.exit(f"make_targets.py: {error}")
