"""The client's one error, GranflowError: what failed, the gRPC status code and
the request's field it names; and reading a file the client is given."""

from __future__ import annotations

import pathlib
import re
from typing import Optional

import grpc

# "scene.channel.depth: must be ..." -> "scene.channel.depth"
# "scene.channel.depth: ...", and "preset (scene.run.time_step): ..." or
# "settings[0] (contacts.default_law.linear.nu): ...": the request's field and,
# in brackets, the path in the scene it made.
_FIELD_PATH = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*(?:\[\d+\])?(?:\.[A-Za-z_][A-Za-z0-9_]*(?:\[\d+\])?)*"
                         r"(?: \([^()]*\))?): ")


class GranflowError(Exception):
    """A refusal or failure: `code` is the gRPC status code (None for one found
    in this process, before any call), `field` the request field the message
    names (e.g. "scene.channel.depth"), or None."""

    def __init__(self, message: str, code: Optional[grpc.StatusCode] = None,
                 field: Optional[str] = None):
        super().__init__(message)
        self.message = message
        self.code = code
        if field is None:
            m = _FIELD_PATH.match(message)
            field = m.group(1) if m else None
        self.field = field

    def __str__(self) -> str:
        return f"{self.code.name}: {self.message}" if self.code is not None else self.message

    @classmethod
    def from_rpc(cls, error: grpc.RpcError) -> "GranflowError":
        code = error.code() if hasattr(error, "code") else None
        details = error.details() if hasattr(error, "details") else str(error)
        return cls(details or str(code), code)


def _read(path: str, what: str) -> bytes:
    try:
        return pathlib.Path(path).read_bytes()
    except OSError as e:
        raise GranflowError(f"{what}: cannot read {path!r}: {e.strerror}", field=what) from None
