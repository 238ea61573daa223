"""JSON text as QGroundControl writes it (Qt's QJsonDocument::toJson(Indented)), so a .plan read
and written back unchanged is the same bytes, and QGroundControl re-saving our files changes nothing.

Qt's layout: four-space indent, object keys sorted, ``"key": value``, an empty array or object
opened and closed on two lines, a double with an integral value printed as an integer (``20``, not
``20.0``) and any other as its shortest round-trip form, NaN as ``null``, a newline at the end.
"""
from __future__ import annotations

import json
import math

INDENT = "    "
_INTEGRAL_LIMIT = 2 ** 53  # beyond it Qt prints doubles in exponent form


def dumps_qt(value) -> str:
    """``value`` (dicts, lists, str, bool, None, int, float) as Qt's indented JSON text."""
    return _value(value, 0) + "\n"


def _number(value: float | int) -> str:
    if isinstance(value, int):
        return str(value)
    if math.isnan(value) or math.isinf(value):
        return "null"  # Qt stores NaN and infinities as null
    if value.is_integer() and abs(value) < _INTEGRAL_LIMIT:
        return str(int(value)) if value != 0 or math.copysign(1.0, value) > 0 else "-0"
    return repr(value)


def _value(value, depth: int) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return _number(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    inner, outer = INDENT * (depth + 1), INDENT * depth
    if isinstance(value, dict):
        rows = [f"{inner}{json.dumps(k, ensure_ascii=False)}: {_value(value[k], depth + 1)}" for k in sorted(value)]
        return "{\n" + "".join(r + ",\n" for r in rows[:-1]) + (rows[-1] + "\n" if rows else "") + outer + "}"
    if isinstance(value, (list, tuple)):
        rows = [inner + _value(v, depth + 1) for v in value]
        return "[\n" + "".join(r + ",\n" for r in rows[:-1]) + (rows[-1] + "\n" if rows else "") + outer + "]"
    raise TypeError(f"not JSON: {type(value).__name__}")
