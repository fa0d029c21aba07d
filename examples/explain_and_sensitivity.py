"""What changed, and what each value does: `phongfit.explain` and `phongfit.sensitivity` on your
own scene file (default: the built-in ShadedCylinder).

1. Make a target: the scene rendered with its first object's GL_SHININESS halved (the change a
   student would see as "the highlight got broader"), as if it were a photograph of the change.
2. Explain it: every candidate group of values (a light's position, its colours, a material's
   shininess, ...) is fitted alone to the target and the groups are ranked; the answer is printed
   as the GL call that makes the change.
3. Sensitivity: for every value, the image ∂image/∂value (forward mode), as a grid of pictures,
   and how much of each value's effect falls inside the highlight and outside it.

Run: python examples/explain_and_sensitivity.py [SCENE] [-o DIR] [--size N] [--force]
writes DIR/target.png, DIR/sensitivity.png and DIR/sensitivity.json (DIR default: .).
"""

import argparse
import pathlib
import sys

import numpy as np

import phongfit

arguments = argparse.ArgumentParser(description=__doc__.splitlines()[0])
arguments.add_argument("scene", nargs="?", help="scene file (default: the built-in ShadedCylinder)")
arguments.add_argument("-o", "--output", default=".", help="folder for the images and JSON (default: .)")
arguments.add_argument("--size", type=int, help="render at N×N pixels instead of the scene's camera size")
arguments.add_argument("--force", action="store_true", help="replace outputs that exist")
args = arguments.parse_args()

scene = phongfit.load_scene(args.scene) if args.scene else phongfit.default_scene()
if args.size:
    data = phongfit.scene_to_dict(scene)
    data["camera"].update(width=args.size, height=args.size)
    data["camera"].pop("aspect", None)
    scene = phongfit.load_scene(data)
output = pathlib.Path(args.output)
output.mkdir(parents=True, exist_ok=True)

# 1. The target: the first object's shininess halved (or, at 0, set to 20).
name = scene.objects[0].name
path = f"objects.{name}.material.shininess"
params, render_fn = phongfit.parametrize(scene, [path])
was = float(params[path])
changed = was / 2 if was > 0 else 20.0
target = np.asarray(render_fn({path: np.asarray(changed, np.float32)}))
try:
    print(
        f"target: {name}'s GL_SHININESS {was:g} -> {changed:g}; "
        f"wrote {phongfit.write_image(output / 'target.png', target, force=args.force)}"
    )

    # 2. Which one change explains the difference?
    print("\nexplaining the difference between the scene's render and the target:")
    print(phongfit.format_explanations(phongfit.explain(scene, target)))

    # 3. What each value does to the image.
    result = phongfit.sensitivity(scene)
    print(
        f"\nsensitivity of {len(result.labels)} values: the highlight is {int(result.highlight.sum())} pixels, "
        f"the rest of the objects {int(result.elsewhere.sum())}"
    )
    print(f"wrote {result.plot(output / 'sensitivity.png', force=args.force)}")
    print(f"wrote {result.write_json(output / 'sensitivity.json', force=args.force)}")
except FileExistsError as error:
    sys.exit(f"explain_and_sensitivity.py: {error}")

# The values that change the highlight most, relative to how much they change everything else.
effects = result.effects
concentration = {label: e["highlight"] / e["elsewhere"] for label, e in effects.items() if e["elsewhere"] > 0}
print("\nwhat changes the highlight (effect in the highlight / effect elsewhere, per pixel):")
for label in sorted(concentration, key=concentration.get, reverse=True)[:8]:
    e = effects[label]
    print(f"  {label:<44} {concentration[label]:6.2f}   ({e['highlight']:.3g} vs {e['elsewhere']:.3g})")
