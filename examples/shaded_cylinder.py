"""The lecture's ShadedCylinder, call by call, as a phongfit scene; writes shaded_cylinder.png.

    glClearColor(0.7, 0.7, 0.7, 1.0);
    glLightModelfv(GL_LIGHT_MODEL_AMBIENT, {0.4, 0.4, 0.4, 1.0});
    glLightModeli(GL_LIGHT_MODEL_TWO_SIDE, GL_TRUE);
    glLoadIdentity();                                   // in init(): the light moves with the eye
    glLightfv(GL_LIGHT0, GL_POSITION, {50.0, 100.0, 30.0, 1.0});
    glMaterialfv(GL_FRONT_AND_BACK, GL_AMBIENT_AND_DIFFUSE, {0.8, 0.3, 0.2, 1.0});
    glMaterialfv(GL_FRONT_AND_BACK, GL_SPECULAR, {1.0, 1.0, 1.0, 1.0});
    glMaterialf(GL_FRONT_AND_BACK, GL_SHININESS, 10.0);
    gluPerspective(30.0, 1.0, 1.0, 20.0);
    gluLookAt(0, 0, 10, 0, 0, 0, 0, 1, 0);
    drawCylinder(10);                                   // 10 strips of quads, y from -1 to 1

Run: python examples/shaded_cylinder.py [OUT.png] [--force]
"""

import sys

import phongfit

scene = phongfit.load_scene(
    {
        "camera": {
            "eye": [0.0, 0.0, 10.0],
            "center": [0.0, 0.0, 0.0],
            "up": [0.0, 1.0, 0.0],
            "fovy": 30.0,
            "near": 1.0,
            "far": 20.0,
            "width": 256,
            "height": 256,
            "clear_color": [0.7, 0.7, 0.7, 1.0],
        },
        "light_model": {"ambient": [0.4, 0.4, 0.4, 1.0], "two_side": True},
        "lights": [{"index": 0, "frame": "eye", "position": [50.0, 100.0, 30.0, 1.0]}],
        "objects": [
            {
                "name": "cylinder",
                "mesh": {"primitive": "cylinder", "strips": 10},
                "material": {
                    "ambient_and_diffuse": [0.8, 0.3, 0.2, 1.0],
                    "specular": [1.0, 1.0, 1.0, 1.0],
                    "shininess": 10.0,
                },
            }
        ],
    }
)

if __name__ == "__main__":
    arguments = [a for a in sys.argv[1:] if a != "--force"]
    output = arguments[0] if arguments else "shaded_cylinder.png"
    try:
        written = phongfit.write_image(output, phongfit.render(scene), force="--force" in sys.argv)
    except FileExistsError as error:
        sys.exit(f"shaded_cylinder.py: {error}")
    print(f"wrote {written.resolve()}")
