"""Configuration errors in helilab's own words: the file, the YAML path, what was expected, what was found.

Every configuration file helilab reads (experiments, rig configurations with their ``safety``
section, Quanser configurations, lab security files) is validated by a pydantic model; this module
turns pydantic's errors into one line such as ``experiments/x.yaml: run: unknown key 'speed'``.
"""

from __future__ import annotations

from typing import Any, Sequence

from pydantic import ValidationError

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


def describe(exc: ValidationError, doc: Any, source: str) -> ConfigError:
    """The first error of a validation, as ``source: yaml.path: message``."""
    errors = exc.errors(include_url=False)
    err = errors[0]
    loc = list(err["loc"])
    if err["type"] == "extra_forbidden":
        path = _document_path(doc, loc[:-1])
        return ConfigError(f"{source}: {yaml_path(path)}: unknown key {loc[-1]!r}")
    if err["type"] == "missing":
        path = _document_path(doc, loc[:-1])
        return ConfigError(f"{source}: {yaml_path(path)}: required key {loc[-1]!r} is missing")
    return ConfigError(f"{source}: {yaml_path(_document_path(doc, loc))}: {_phrase(err)}")
