"""The errors phongfit raises for what it refuses, each one line that names what was wrong."""


class SceneError(ValueError):
    """A scene, mesh or image that phongfit refuses, as GL refuses a call with GL_INVALID_VALUE.

    The message is one line: `file: key: what is wrong and what is valid`, so that the CLI can
    print it as it is, and nothing has been computed or written when it is raised.
    """

    def __init__(self, source: str, key: str, message: str):
        self.source = source
        self.key = key
        self.message = message
        super().__init__(f"{source}: {key}: {message}" if key else f"{source}: {message}")


class ArgumentError(SceneError):
    """A Python argument that phongfit refuses, named as the caller wrote it:
    `argument: key: what is wrong and what is valid` (`key`, when given, is the part of the
    argument at fault, such as one free path). The command line prints it with the argument's
    flag in its place (`flag`)."""

    def __init__(self, argument: str, key: str, message: str):
        self.argument = argument
        super().__init__(argument, key, message)

    def with_flag(self, flags: dict[str, str]) -> str:
        """The message with the argument named by its command-line flag: `flags[argument]`, or
        `--argument-name` by default."""
        flag = flags.get(self.argument, "--" + self.argument.replace("_", "-"))
        return f"{flag}: {self.key}: {self.message}" if self.key else f"{flag}: {self.message}"


class TargetEncodingWarning(UserWarning):
    """A target file whose metadata declares a colour encoding other than the one it is read in."""
