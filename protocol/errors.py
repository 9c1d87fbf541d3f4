"""The project's errors: one root, ``KheperaError``, so a user can catch every error the stack raises on purpose.

Under it: ``ProtocolError`` (the wire contract), ``ConfigError`` (a configuration or file that cannot be used),
and, in their own modules, the serial link's ``LinkError`` and ``WireError``, the map file's ``MapFileError``,
a request handler's ``ServiceError`` and the recording tools' errors.
"""


class KheperaError(Exception):
    """The root of every error the project raises on purpose (not programming errors)."""


class ConfigError(KheperaError, ValueError):
    """A configuration value, option or input file that cannot be used; the message says which and why."""


class ProtocolError(KheperaError, ValueError):
    """A payload, key or value that does not satisfy ``PROTOCOL.md``.

    Every decode, validation and key error of the project is this type, so a
    receiver needs exactly one ``except`` to count and drop bad input.
    """

    def __init__(self, message: str, *, schema: str = "", field: str = ""):
        self.schema = schema
        self.field = field
        where = schema + (f".{field}" if field else "") if schema else field
        super().__init__(f"{where}: {message}" if where else message)
