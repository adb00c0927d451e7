"""A config's problems as one line a key: pydantic's errors, the keys written past the
schema, in the file's own words (``robot.base_mass = -1: expected a number > 0``)."""

from __future__ import annotations

import copy
from typing import Any

from pydantic import ValidationError

from upright.errors import ConfigError


def _failed(source: str, problems: list[str]) -> ConfigError:
    """One error for every problem: the first in the message, all of them in ``problems``."""
    lines = [f"{source}: {problem}" for problem in dict.fromkeys(problems)]
    more = len(lines) - 1
    message = lines[0] + (f" (and {more} more problem{'s' if more > 1 else ''})" if more else "")
    return ConfigError(message, lines)


def _beyond(data: dict[str, Any], error: ValidationError, source: str) -> list[str]:
    """The problems behind the structural ones: the keys pydantic refused are taken out (their
    defaults take their place) and the rest is checked again, so that one report names every
    problem. Problems at a key already reported are not repeated."""
    pruned = copy.deepcopy(data)
    places = set()
    for problem in error.errors(include_url=False):
        parts = _parts(problem["loc"])
        places.add(_path(problem["loc"]))
        node: Any = pruned
        try:
            for part in parts[:-1]:
                node = node[part]
        except (KeyError, IndexError, TypeError):
            return []
        if not parts or not isinstance(node, dict) or parts[-1] not in node:
            return []  # e.g. a missing key inside a list element: nothing to take out
        del node[parts[-1]]
    from upright.config.parse import parse_config  # the rest of the file, validated again

    try:
        parse_config(pruned, source=source)
    except ConfigError as more:
        return [line.removeprefix(f"{source}: ") for line in more.problems
                if not any(line.removeprefix(f"{source}: ").startswith(place)
                           for place in places)]
    return []


def _problems(error: ValidationError) -> list[str]:
    """pydantic's report as lines: each key's path, its value and what was expected (one line
    per key, where pydantic tried several union branches for it)."""
    lines: dict[str, str] = {}
    for problem in error.errors(include_url=False):
        location = _path(problem["loc"])
        kind = problem["type"]
        if kind == "extra_forbidden":
            text = f"unknown key {location!r}"
        elif kind == "missing":
            text = f"{location}: missing"
        elif kind == "value_error":  # a validator's own message, which names the key
            text = f"{location}.{problem['msg'].removeprefix('Value error, ')}"
        else:
            text = (f"{location} = {problem.get('input')!r}: expected "
                    f"{_expected(kind, problem['msg'])}")
        lines.setdefault(location, text)
    return list(lines.values())


def _path(location: tuple[int | str, ...]) -> str:
    """The key's dotted path (``disturbance[1].time``), without the union branches pydantic
    tried, and without a trailing list index (an element of a list: name the list)."""
    text = ""
    for part in _parts(location):
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text


def _parts(location: tuple[int | str, ...]) -> list[int | str]:
    parts = [part for part in location if not _is_type_tag(part)]
    while parts and isinstance(parts[-1], int):
        parts.pop()
    return parts


def _is_type_tag(part: object) -> bool:
    # pydantic names the union branch it tried (e.g. "list[float]"); it is not part of the path
    return isinstance(part, str) and ("[" in part or part in {"float", "int", "str"})


def _expected(kind: str, message: str) -> str:
    if kind in {"finite_number"}:
        return "a finite number (no inf or nan)"
    if kind.startswith("int"):
        return "an integer"
    if kind.startswith("float"):
        return "a number"
    if kind == "literal_error":
        return message.removeprefix("Input should be ")
    if kind.startswith("list"):
        return "a list"
    if kind.startswith("model") or kind.startswith("dict"):
        return "a table"
    return message[0].lower() + message[1:] if message else kind
