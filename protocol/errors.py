"""The one error type of the wire contract."""


class ProtocolError(ValueError):
    """A payload, key or value that does not satisfy ``PROTOCOL.md``.

    Every decode, validation and key error of the project is this type, so a
    receiver needs exactly one ``except`` to count and drop bad input.
    """

    def __init__(self, message: str, *, schema: str = "", field: str = ""):
        self.schema = schema
        self.field = field
        where = schema + (f".{field}" if field else "") if schema else field
        super().__init__(f"{where}: {message}" if where else message)
