"""Validation errors of scene files in the file's own words.

pydantic reports errors against its own types ("Input should be a valid dictionary or instance
of DirectorAngles", locations through ``tuple[float, float, float]`` or ``constrained-float``);
:func:`describe_errors` turns them into one line per problem that names the key as the file
spells it (``structures[0].director``), the value as TOML writes it and what is allowed. Unknown
keys list the keys allowed there, with the closest one as a did-you-mean. A value that may take
several forms (a director as angles or as a vector) gets one line listing the forms, unless it
clearly meant one of them: then that form's own problem is reported.
"""

from __future__ import annotations

import difflib
import json
import re
import types
import typing
from typing import Any

from pydantic import BaseModel, ValidationError

# Error types saying "this is not the right kind of value" (as opposed to a right kind out of range).
_KIND_ERRORS = {
    "model_type",
    "model_attributes_type",
    "dict_type",
    "tuple_type",
    "list_type",
    "float_type",
    "float_parsing",
    "int_type",
    "int_parsing",
    "int_from_float",
    "bool_type",
    "bool_parsing",
    "string_type",
    "literal_error",
    "none_required",
}

_PATTERNS = {
    r"^[A-Za-z0-9_.+-]+$": "may hold only letters, digits, '_', '.', '+' and '-'",
    r"^(auto|cpu|cuda|cuda:\d+)$": "must be 'auto', 'cpu', 'cuda' or 'cuda:N'",
}


def toml_text(value: Any) -> str:
    """A value as a scene file writes it: true/false, "text", [1.0, 2.0], { key = value }."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_text(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {toml_text(v)}" for k, v in value.items()) + " }"
    return repr(value)


def _form(tag: str, table: type[BaseModel] | None = None) -> str:
    """What a union member's tag (pydantic's name of one allowed type) means in a scene file;
    table: the model among the members, whose tag is its class name."""
    if table is not None and tag == table.__name__:
        return "a table { " + ", ".join(f"{k} = ..." for k in table.model_fields) + " }"
    if tag.startswith("tuple["):
        items = tag[len("tuple[") : -1].split(", ")
        kind = (
            "numbers" if all(i in ("float", "constrained-float", "int", "constrained-int") for i in items) else "items"
        )
        return f"a list of {len(items)} {kind}"
    if tag.startswith("list["):
        return "a list"
    if tag.startswith("literal["):
        return " or ".join(t.strip() for t in tag[len("literal[") : -1].split(","))
    if "float" in tag:
        return "a number"
    if "int" in tag:
        return "a whole number"
    return {"str": "a text string", "bool": "true or false", "none": ""}.get(tag, "a table { key = value, ... }")


def _phrase(e: dict) -> str:
    """The allowed values of one pydantic error, as "must be ..."."""
    kind, msg, ctx, value = e["type"], e["msg"], e.get("ctx") or {}, e.get("input")
    if kind == "missing":
        return "is required"
    if kind in ("float_type", "float_parsing", "int_type", "int_parsing", "int_from_float"):
        what = "a whole number" if kind.startswith("int") else "a number"
        if isinstance(value, bool):
            return f"must be {what}, not {toml_text(value)}"
        return f"must be {what}" + (" (without quotes)" if isinstance(value, str) else "")
    if kind in ("bool_type", "bool_parsing"):
        return "must be true or false"
    if kind == "string_type":
        return 'must be a text string (in quotes, "...")'
    if kind in ("tuple_type", "list_type"):
        return "must be a list [...]"
    if kind in ("model_type", "model_attributes_type", "dict_type"):
        return "must be a table { key = value, ... }"
    if kind == "literal_error":
        return f"must be {ctx.get('expected', msg.removeprefix('Input should be '))}"
    if kind in ("too_long", "too_short"):
        bound = "at most" if kind == "too_long" else "at least"
        limit = ctx.get("max_length" if kind == "too_long" else "min_length")
        return f"must have {bound} {limit} item(s), not {ctx.get('actual_length')}"
    if kind == "string_pattern_mismatch":
        return _PATTERNS.get(ctx.get("pattern"), f"must match the pattern {ctx.get('pattern')}")
    if kind == "string_too_short":
        return "must not be empty"
    if kind == "finite_number":
        return "must be a finite number"
    return re.sub(r"^Input should be\b", "must be", msg.removeprefix("Value error, "))


def _candidates(annotation) -> list[type[BaseModel]]:
    """The pydantic models an annotation can hold (through Annotated, unions and lists)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _candidates(typing.get_args(annotation)[0])
    if origin in (typing.Union, types.UnionType, list, tuple):
        return [m for a in typing.get_args(annotation) for m in _candidates(a)]
    return []


def _candidates_at(root: type[BaseModel], path: list, data: Any) -> list[type[BaseModel]]:
    """The models the field at ``path`` may hold (the table form of a union such as a director)."""
    parent = _model_at(root, list(path[:-1]), data) if path else None
    if parent is None or not path or path[-1] not in parent.model_fields:
        return []
    return _candidates(parent.model_fields[path[-1]].annotation)


def _model_at(root: type[BaseModel], path: list, data: Any) -> type[BaseModel] | None:
    """The model whose keys are allowed at ``path`` (keys and list indices into ``data``)."""
    model, node = root, data
    for part in path:
        if isinstance(part, int):
            node = node[part] if isinstance(node, list) and -len(node) <= part < len(node) else None
            continue
        if model is None or part not in model.model_fields:
            return None
        options = _candidates(model.model_fields[part].annotation)
        node = node.get(part) if isinstance(node, dict) else None
        item = node[0] if isinstance(node, list) and node else node
        model = options[0] if options else None
        for m in options:  # a tagged union (structures): the member named by the entry's type
            tag = m.model_fields.get("type")
            if isinstance(item, dict) and tag is not None and tag.default == item.get("type"):
                model = m
    return model


def _locate(loc: tuple, kind: str, data: Any, tags: tuple) -> tuple[list, int | None, str]:
    """(path as the file spells it, index in that path where a union chose between forms or
    None, the form's tag): the parts of pydantic's location that are not keys or indices of the
    data are its names of types (a union's members, the structure type) and are dropped."""
    path, root, tag, node = [], None, "", data
    for k, part in enumerate(loc):
        if isinstance(node, dict) and part in node:
            path.append(part)
            node = node[part]
        elif isinstance(node, list) and isinstance(part, int) and -len(node) <= part < len(node):
            path.append(part)
            node = node[part]
        elif k == len(loc) - 1 and kind == "missing":
            path.append(part)  # a missing key, or an index past the end of a list
        elif part in tags:
            continue  # the structure type's name after structures[k]
        elif root is None:
            root, tag = len(path), str(part)
    return path, root, tag


def _either(options: list[str]) -> str:
    """'a', 'b' or 'c'."""
    return options[0] if len(options) == 1 else ", ".join(options[:-1]) + " or " + options[-1]


def _spell(path: list) -> str:
    text = ""
    for part in path:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text


def _value_at(data: Any, path: list):
    node = data
    for part in path:
        try:
            node = node[part]
        except (KeyError, IndexError, TypeError):
            return None
    return node


def _line(e: dict, path: list, data: Any, model: type[BaseModel], tags: tuple) -> str:
    where = _spell(path) or "(file)"
    if e["type"] == "extra_forbidden":
        allowed = list((_model_at(model, path[:-1], data) or model).model_fields)
        close = difflib.get_close_matches(str(path[-1]), allowed, n=1, cutoff=0.6)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        return f"{where}: unknown key{hint} (allowed here: {', '.join(allowed)})"
    if e["type"] in ("union_tag_invalid", "union_tag_not_found"):
        ctx = e.get("ctx") or {}
        key = ctx.get("discriminator", "type").strip("'")
        expected = _either(ctx["expected_tags"].split(", ") if ctx.get("expected_tags") else [repr(t) for t in tags])
        if e["type"] == "union_tag_not_found":
            return f"{where}.{key} is required: {expected}"
        return f"{where}.{key} = {toml_text(ctx.get('tag'))}: must be {expected}"
    if not path and e["type"] == "value_error":
        return _phrase(e)  # a check of the whole file: its message names the keys
    if e["type"] == "missing" and path and isinstance(path[-1], int):
        items = _value_at(data, path[:-1])
        return f"{_spell(path[:-1])} = {toml_text(items)}: too few items (item {path[-1]} is missing)"
    if e["type"] == "missing":
        return f"{where} is required"
    value = e.get("input")
    shown = "" if isinstance(value, dict) else f" = {toml_text(value)}"
    return f"{where}{shown}: {_phrase(e)}"


def describe_errors(err: ValidationError, data: Any, model: type[BaseModel], tags: tuple = ()) -> list[str]:
    """One line per problem of a failed ``model.model_validate(data)`` (see the module)."""
    groups: dict[tuple, dict[str, list]] = {}
    plain: list[tuple[dict, list]] = []
    for e in err.errors():
        path, root, tag = _locate(tuple(e["loc"]), e["type"], data, tags)
        if root is None:
            plain.append((e, path))
        else:
            groups.setdefault(tuple(path[:root]), {}).setdefault(tag, []).append((e, path))
    lines = [_line(e, path, data, model, tags) for e, path in plain]
    for root, forms in groups.items():
        tables = _candidates_at(model, list(root), data)
        table = tables[0] if tables else None
        # A form that accepted the value's kind (a table for the angles, a list for the vector)
        # tells what was meant: report its own problems, not the other forms'.
        meant = {
            tag: errs
            for tag, errs in forms.items()
            if not any(len(p) == len(root) and e["type"] in _KIND_ERRORS for e, p in errs)
        }
        if meant:
            for tag, errs in meant.items():
                for e, path in errs:
                    if e["type"] == "missing" and len(path) > len(root) and isinstance(path[-1], int):
                        value = _value_at(data, list(root))
                        lines.append(f"{_spell(list(root))} = {toml_text(value)}: must be {_form(tag, table)}")
                    else:
                        lines.append(_line(e, path, data, model, tags))
        else:
            value = _value_at(data, list(root))
            allowed = [f for f in dict.fromkeys(_form(tag, table) for tag in forms) if f]
            lines.append(f"{_spell(list(root))} = {toml_text(value)}: must be {' or '.join(allowed)}")
    return list(dict.fromkeys(lines))
