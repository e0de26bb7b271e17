"""Configuration errors in helilab's own words: the file, the YAML path, what was expected, what was found.

Every configuration file helilab reads (experiments, rig configurations with their ``safety``
section, Quanser configurations, lab security files) is validated by a pydantic model; this module
turns pydantic's errors into one line such as ``experiments/x.yaml: run: unknown key 'durationn'
(did you mean 'duration'?)``. An unknown key is reported before any other error of the file (a
misspelt required key is then named as the typo it is, not as a missing key), with the closest key
the section knows (:func:`difflib.get_close_matches`).
"""

from __future__ import annotations

import difflib
import types
import typing
from typing import Any, Sequence

from pydantic import BaseModel, ValidationError

from vehicles.errors import UserError


class ConfigError(UserError, ValueError):
    """A configuration file that cannot be used; the message starts with the file and the YAML path."""


class UsageError(UserError, ValueError):
    """A command-line option that cannot be used; the message starts with the option."""


def yaml_path(parts: Sequence[Any]) -> str:
    """['fleet', 2, 'params', 'm_h'] -> 'fleet[2].params.m_h'; [] -> '(top level)'."""
    out = ""
    for part in parts:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def _document_path(doc: Any, loc: Sequence[Any]) -> list[Any]:
    """The part of pydantic's location that exists in the document (drops union-member tags)."""
    path, node = [], doc
    for part in loc:
        if isinstance(node, dict) and part in node:
            node = node[part]
            path.append(part)
        elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            node = node[part]
            path.append(part)
        elif isinstance(node, dict) and isinstance(part, str) and not _is_tag(part):
            path.append(part)  # a missing or unknown key: name it
            break
    return path


def _is_tag(part: str) -> bool:
    """pydantic names union members and validators in locations, e.g. 'list[float]' or 'function-after[..]'."""
    return any(c in part for c in "[]():") or part in {"str", "dict", "list", "float", "int", "bool", "none"}


def _num(x: Any) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def _found(value: Any) -> str:
    if value is None:
        return "nothing"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, float):
        return f"{value:g}"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _phrase(err: dict) -> str:
    """One pydantic error in helilab's phrasing."""
    kind, ctx, value = err["type"], err.get("ctx") or {}, err.get("input")
    if kind == "greater_than":
        return f"must be > {_num(ctx['gt'])}, got {_found(value)}"
    if kind == "greater_than_equal":
        return f"must be >= {_num(ctx['ge'])}, got {_found(value)}"
    if kind == "less_than":
        return f"must be < {_num(ctx['lt'])}, got {_found(value)}"
    if kind == "less_than_equal":
        return f"must be <= {_num(ctx['le'])}, got {_found(value)}"
    if kind == "finite_number":
        return f"must be a finite number, got {_found(value)}"
    if kind == "int_parsing_size":
        return f"a whole number this large is not allowed, got {_found(value)}"
    if kind in ("float_type", "float_parsing", "int_type", "int_parsing", "int_from_float"):
        want = "a whole number" if kind.startswith("int") else "a number"
        return f"expected {want}, got {_found(value)}"
    if kind in ("bool_type", "bool_parsing"):
        return f"expected true or false, got {_found(value)}"
    if kind in ("string_type",):
        return f"expected text, got {_found(value)}"
    if kind in ("dict_type", "model_type", "model_attributes_type"):
        return f"expected a mapping, got {_found(value)}"
    if kind in ("list_type", "tuple_type"):
        return f"expected a list, got {_found(value)}"
    if kind == "too_short":
        n = ctx.get("min_length", 1)
        return "must not be empty" if n == 1 else f"needs at least {n} items, got {ctx.get('actual_length')}"
    if kind == "too_long":
        return f"allows at most {ctx.get('max_length')} items, got {ctx.get('actual_length')}"
    if kind == "literal_error":
        return f"expected {ctx.get('expected')}, got {_found(value)}"
    if kind == "enum":
        return f"expected {ctx.get('expected')}, got {_found(value)}"
    if kind == "string_pattern_mismatch":
        return f"{_found(value)} is not a valid name (letters, digits, _ and -, starting with a letter)"
    if kind == "union_tag_invalid":
        return f"unknown {ctx.get('discriminator', 'kind').strip(chr(39))} {ctx.get('tag')!r}; known: " \
               f"{ctx.get('expected_tags')}"
    if kind == "union_tag_not_found":
        return f"needs a {ctx.get('discriminator', 'type').strip(chr(39))} key"
    if kind in ("value_error", "assertion_error"):
        return str(ctx.get("error", err["msg"])).removeprefix("Value error, ")
    return err["msg"][0].lower() + err["msg"][1:]


def first_error(exc: ValidationError) -> dict:
    """The error to report: the first unknown key if there is one, else the first error."""
    errors = exc.errors(include_url=False)
    return next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])


def _models(annotation: Any) -> list[type[BaseModel]]:
    """The pydantic models an annotation can hold (through Annotated, Optional, unions, lists, dicts)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Annotated:
        return _models(args[0])
    if origin is dict:
        return _models(args[1]) if len(args) == 2 else []
    if origin in (list, tuple, set, typing.Union, types.UnionType):
        return [m for a in args for m in _models(a)]
    return []


def _keys(model: type[BaseModel]) -> list[str]:
    return [f.alias or name for name, f in model.model_fields.items()]


def known_keys(model: type[BaseModel], loc: Sequence[Any]) -> list[str]:
    """The keys the section at pydantic location ``loc`` (without the key itself) accepts under ``model``.

    Location parts that name no field (list indices, mapping keys, union tags and member names) keep
    the candidate sections; a union tag or member name that picks some of them narrows them."""
    current = [model]
    for part in loc:
        if isinstance(part, int):
            continue
        fields = [f for m in current for name, f in m.model_fields.items() if part in (name, f.alias)]
        if fields:
            current = [m for f in fields for m in _models(f.annotation)]
            continue
        picked = [m for m in current if m.__name__ == part or any(
            typing.get_origin(f.annotation) is typing.Literal and part in typing.get_args(f.annotation)
            for f in m.model_fields.values())]
        current = picked or current
    return list(dict.fromkeys(k for m in current for k in _keys(m)))


def did_you_mean(key: Any, known: Sequence[str]) -> str:
    """`` (did you mean 'duration'?)`` for the known key closest to ``key``; else the known keys, if few."""
    if not known:
        return ""
    close = difflib.get_close_matches(str(key), list(known), n=1, cutoff=0.6)
    if close:
        return f" (did you mean {close[0]!r}?)"
    return f" (known: {', '.join(known)})" if len(known) <= 12 else ""


def unknown_key_hint(err: dict, model: type[BaseModel] | None) -> str:
    """:func:`did_you_mean` for an ``extra_forbidden`` error of ``model``; "" for any other error."""
    if model is None or err["type"] != "extra_forbidden":
        return ""
    loc = list(err["loc"])
    return did_you_mean(loc[-1], known_keys(model, loc[:-1]))


def describe(exc: ValidationError, doc: Any, source: str, model: type[BaseModel] | None = None) -> ConfigError:
    """The error to report of a validation (:func:`first_error`), as ``source: yaml.path: message``;
    an unknown key of ``model`` (the validated model) with the closest key it knows."""
    err = first_error(exc)
    loc = list(err["loc"])
    if err["type"] == "extra_forbidden":
        path = _document_path(doc, loc[:-1])
        return ConfigError(f"{source}: {yaml_path(path)}: unknown key {loc[-1]!r}{unknown_key_hint(err, model)}")
    if err["type"] == "missing":
        path = _document_path(doc, loc[:-1])
        return ConfigError(f"{source}: {yaml_path(path)}: required key {loc[-1]!r} is missing")
    return ConfigError(f"{source}: {yaml_path(_document_path(doc, loc))}: {_phrase(err)}")
