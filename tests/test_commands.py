"""The command as a table of commands, as pip's is: each name's module declares its flags
(`add`) and does its work (`run`, the exit status); `main` alone turns what a command refuses,
and a Ctrl-C, into a message and an exit status; and the library never imports the command."""

import ast
import pathlib
import re

import pytest

import phongfit
from phongfit import internals

SOURCE = pathlib.Path(phongfit.__file__).parent


def test_every_command_of_the_table_has_a_module_with_add_and_run(capsys):
    for name in internals.COMMANDS:
        module = internals.command(name)
        assert callable(module.add) and callable(module.run), name
        with pytest.raises(SystemExit) as caught:
            internals.main([name, "--help"])
        assert caught.value.code == 0 and capsys.readouterr().out.startswith(f"usage: phongfit {name} "), name
    with pytest.raises(SystemExit) as caught:
        internals.main(["--help"])
    assert caught.value.code == 0
    assert re.findall(r"^    (\S+)", capsys.readouterr().out, re.M) == list(internals.COMMANDS)


def test_an_unknown_command_is_refused_by_the_parser(capsys):
    with pytest.raises(SystemExit) as caught:
        internals.main(["fits", "scene.toml"])
    assert caught.value.code == 2
    assert "invalid choice: 'fits'" in capsys.readouterr().err


@pytest.mark.parametrize(
    "raised, status, line",
    [
        (phongfit.SceneError("s.toml", "lights[0].w", "is NaN"), 2, "error: s.toml: lights[0].w: is NaN"),
        (phongfit.ArgumentError("targets", "", "one per scene"), 2, "error: --target: one per scene"),
        (phongfit.ArgumentError("max_steps", "", "must be >= 1"), 2, "error: --max-steps: must be >= 1"),
        (FileExistsError("out.png: exists; pass --force to replace it"), 2, "error: out.png: exists; pass --force"),
        (KeyboardInterrupt(), 130, "interrupted; nothing was written"),
    ],
)
def test_what_a_command_raises_is_one_line_and_an_exit_status(monkeypatch, capsys, raised, status, line):
    def run(args):
        raise raised

    monkeypatch.setattr(internals.command("quiz"), "run", run)
    assert internals.main(["quiz"]) == status
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("phongfit quiz: ") and line in err, err


def test_a_command_returns_its_exit_status(monkeypatch):
    monkeypatch.setattr(internals.command("quiz"), "run", lambda args: 1)
    assert internals.main(["quiz"]) == 1


def module_name(path: pathlib.Path) -> str:
    parts = list(path.relative_to(SOURCE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in SOURCE.rglob("*.py")}


def imports(name: str) -> set[str]:
    """The phongfit modules that module `name` imports, at its top or inside a function (`x` of
    `from . import x` counted as the module it names where there is one, else as `.`)."""
    path = MODULES[name]
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = ".".join(package[: len(package) - node.level + 1] + ([node.module] if node.module else []))
            found |= {f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names}
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
    return found


def test_the_library_never_imports_the_command_nor_the_checks_the_batches():
    """The command is above the library: only `__main__` and `internals` (the tests' door) import
    `_cli`; and the library's batches (`_batch`) import nothing of the command's checks."""
    modules = {name: imports(name) for name in MODULES}
    for name, imported in modules.items():
        if name.startswith("phongfit._cli") or name in ("phongfit.__main__", "phongfit.internals"):
            continue
        assert not {m for m in imported if m.startswith("phongfit._cli")}, name
    assert not {m for m in modules["phongfit._batch"] if m.startswith(("phongfit._cli", "phongfit._checks"))}
    for name, imported in modules.items():  # a command's module imports the API, not its own package
        if name.startswith("phongfit._cli."):
            assert "phongfit._cli" not in imported, name
