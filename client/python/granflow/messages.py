"""The request messages the client builds from Python values: a scene from a
mapping, a path or JSON text; settings by path; insert overrides."""

from __future__ import annotations

import json
import os
from typing import Any, Mapping, Optional

from google.protobuf import json_format

from granflow.v1 import scene_pb2, service_pb2

from .errors import GranflowError, _read


def _setting_text(value: Any) -> str:
    """A setting's value as the server reads it: true/false, a number in its
    shortest exact form (repr), or the string itself."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return value
    raise GranflowError(f"a setting's value must be a number, a bool or a string, got "
                        f"{type(value).__name__}", field="settings")


def _add_settings(request, settings: Optional[Mapping[str, Any]]) -> None:
    for path, value in (settings or {}).items():
        request.settings.add(path=path, value=_setting_text(value))


def _scene_message(scene) -> scene_pb2.Scene:
    if isinstance(scene, scene_pb2.Scene):
        return scene
    if isinstance(scene, (str, os.PathLike)):
        text = _read(os.fspath(scene), "scene").decode("utf-8", errors="replace")
        try:
            scene = json.loads(text)
        except json.JSONDecodeError as e:
            raise GranflowError(f"scene: {os.fspath(scene)} is not JSON: {e}",
                                field="scene") from None
    if not isinstance(scene, Mapping):
        raise GranflowError(f"scene: a dict, a path or a granflow.v1.Scene, not "
                            f"{type(scene).__name__}", field="scene")
    try:
        return json_format.ParseDict(scene, scene_pb2.Scene())
    except json_format.ParseError as e:
        raise GranflowError(f"scene: {e}", field="scene") from None


def _inserts_message(inserts) -> service_pb2.InsertOverride:
    m = service_pb2.InsertOverride()
    if isinstance(inserts, Mapping):
        m.count = int(inserts.get("count", len(inserts.get("x", ()))))
        if "diameter" in inserts:
            m.diameter = inserts["diameter"]
        if "height" in inserts:
            m.height = inserts["height"]
        m.x.extend(inserts.get("x", ()))
        return m
    inserts = list(inserts)
    m.count = len(inserts)
    for key in ("diameter", "height"):
        values = {i[key] for i in inserts if key in i}
        if len(values) > 1:
            raise GranflowError(f"inserts: every insert of a preset has the same {key}, "
                                f"not {sorted(values)}", field="inserts")
        if values:
            setattr(m, key, values.pop())
    xs = [i["x"] for i in inserts if "x" in i]
    if xs and len(xs) != len(inserts):
        raise GranflowError("inserts: give x for every insert or for none", field="inserts")
    m.x.extend(xs)
    return m
