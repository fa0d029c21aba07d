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
