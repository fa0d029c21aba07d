"""`phongfit quiz`: the lecture's quiz answered by computation."""

import argparse

from ._flags import print_json


def add(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Answer the lecture's questions (what changes the highlight; which frame the light is in; when normals "
        "need M^-T) by inverse solves and the evaluator, on the ShadedCylinder or on --scene; exit 1 if an answer "
        "is not the expected one. On a scene of several objects Q1 asks of the object with the brightest highlight, "
        "answered by its own material and its lights. A question the scene lacks something for (a light, a specular "
        "highlight) says so as its answer."
    )
    parser.add_argument("--scene", metavar="SCENE", help="ask the questions of this scene file (.toml or .json)")
    print_json(parser, "the answers")
    parser.set_defaults(inputs={"scene": "scene"}, outputs={})


def run(args: argparse.Namespace) -> int:
    import json

    from ..tools.quiz import format_answers, quiz

    answers = quiz(args.scene)
    print(json.dumps([a.to_dict() for a in answers], indent=2) if args.json else format_answers(answers))
    return 0 if all(a.ok for a in answers) else 1
