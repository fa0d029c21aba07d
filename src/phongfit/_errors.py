"""The errors phongfit raises for what it refuses, each one line that names what was wrong."""


class PhongfitError(ValueError):
    """Something phongfit refuses, in one line: `where: key: what is wrong and what is valid`
    (`key`, when given, is the part at fault). Nothing has been computed or written when it is
    raised. A `ValueError`, so that code catching those catches it."""

    def __init__(self, where: str, key: str, message: str):
        self.key = key
        self.message = message
        super().__init__(f"{where}: {key}: {message}" if key else f"{where}: {message}")


class SceneError(PhongfitError):
    """A scene, mesh or image that phongfit refuses, as GL refuses a call with GL_INVALID_VALUE:
    `file: key: what is wrong and what is valid`, which the CLI prints as it is."""

    def __init__(self, source: str, key: str, message: str):
        self.source = source
        super().__init__(source, key, message)


class ArgumentError(PhongfitError):
    """A Python argument that phongfit refuses, named as the caller wrote it:
    `argument: key: what is wrong and what is valid` (`key`, when given, is the part of the
    argument at fault, such as one free path). The command line prints it with the argument's
    flag in its place (`with_flag`)."""

    def __init__(self, argument: str, key: str, message: str):
        self.argument = argument
        super().__init__(argument, key, message)

    def with_flag(self, flags: dict[str, str]) -> str:
        """The message with the argument named by its command-line flag: `flags[argument]`, or
        `--argument-name` by default."""
        flag = flags.get(self.argument, "--" + self.argument.replace("_", "-"))
        return f"{flag}: {self.key}: {self.message}" if self.key else f"{flag}: {self.message}"


class LossyTargetWarning(UserWarning):
    """An 8-bit target that shows JPEG's block structure, fitted as if its error were rounding."""


class TargetEncodingWarning(UserWarning):
    """A target file whose metadata declares a colour encoding other than the one it is read in."""
