"""What is wrong with a request, said for the person who wrote it: msgspec's validation errors
("Expected `array | null`, got `int` - at `$.q`") put in words that name the field first, say what
it takes, and, for a field the request has no use for, which fields it does take (with a guess
at the one that was meant).

The words are the client's language, not Python's: JSON's types (an array, a number, an
object), and a field's path as a client writes it (`kp[0]`, `gains.kp`).
"""

from __future__ import annotations

import difflib
import re

import msgspec

#: msgspec's type names, in JSON's words.
_TYPE_WORDS = {
    "array": "an array",
    "object": "an object",
    "float": "a number",
    "int": "an integer",
    "str": "a string",
    "bool": "true or false",
    "null": "null",
}
_AT = re.compile(r"^(?P<what>.*?)(?: - at `\$(?P<path>[^`]*)`)?$", re.S)
_UNKNOWN = re.compile(r"^Object contains unknown field `(?P<field>[^`]*)`$")
_MISSING = re.compile(r"^Object missing required field `(?P<field>[^`]*)`$")
_MISMATCH = re.compile(r"^Expected `(?P<expected>[^`]*)`, got `(?P<got>[^`]*)`$")
_BOUND = re.compile(r"^Expected `(?P<expected>[^`]*)` (?P<bound>[<>]=? .*)$")
_LENGTH = re.compile(r"^Expected `(?P<expected>[^`]*)` of length (?P<bound>[<>]=? \d+)$")
_ENUM = re.compile(r"^Invalid enum value (?P<value>.*)$")
_BOUND_WORDS = {">=": "at least", "<=": "at most", ">": "more than", "<": "less than"}


def _words(types: str) -> str:
    """`array | null` -> 'an array or null'."""
    return " or ".join(_TYPE_WORDS.get(name.strip(), name.strip()) for name in types.split("|"))


def _field_list(kind: type) -> str:
    """'takes: a, b' or 'takes no fields'."""
    fields = getattr(kind, "__struct_fields__", ())
    return f"takes: {', '.join(fields)}" if fields else "takes no fields"


def _unknown(field: str, path: str, kind: type) -> str:
    if path:  # inside a nested object: its fields are not the request's
        return f"unknown field `{field}` in `{path.lstrip('.')}`"
    fields = list(getattr(kind, "__struct_fields__", ()))
    guess = difflib.get_close_matches(field, fields, n=1, cutoff=0.5)
    hint = f": did you mean `{guess[0]}`?" if guess else "."
    return f"unknown field `{field}`{hint} This request {_field_list(kind)}"


def _bound(bound: str) -> str:
    operator, _, value = bound.partition(" ")
    return f"{_BOUND_WORDS.get(operator, operator)} {value}"


def _what(what: str, subject: str, kind: type) -> str:
    """One message of msgspec's about `subject` (a field's path, or 'the request')."""
    if match := _MISSING.match(what):
        return f"missing required field `{match['field']}` (this request {_field_list(kind)})"
    if match := _MISMATCH.match(what):
        return f"{subject} must be {_words(match['expected'])}, not {_words(match['got'])}"
    if match := _LENGTH.match(what):
        count = _bound(match["bound"])
        return f"{subject} must have {count} {'entry' if count.endswith(' 1') else 'entries'}"
    if match := _BOUND.match(what):
        return f"{subject} must be {_words(match['expected'])} {_bound(match['bound'])}"
    return f"{subject}: {what}" if subject != "the request" else what


def _literals(info: msgspec.inspect.Type) -> tuple[object, ...]:
    """The values a field's type allows, where it (or its items) is a choice of literals."""
    if isinstance(info, msgspec.inspect.LiteralType):
        return info.values
    if isinstance(info, msgspec.inspect.UnionType):
        return tuple(value for member in info.types for value in _literals(member))
    if isinstance(info, msgspec.inspect.Metadata):
        return _literals(info.type)
    if isinstance(info, msgspec.inspect.ListType):
        return _literals(info.item_type)
    return ()


def _choices(kind: type, path: str) -> str:
    """', one of: a, b, c' for the top-level field of `path`, or '' when it is no choice."""
    field = re.split(r"[.\[]", path.lstrip("."), maxsplit=1)[0]
    try:
        info = msgspec.inspect.type_info(kind)
    except (TypeError, ValueError):
        return ""
    for member in getattr(info, "fields", ()):
        if member.name == field and (values := _literals(member.type)):
            return f": it must be one of {', '.join(map(str, values))}"
    return ""


def explain(error: msgspec.ValidationError, kind: type) -> str:
    """The error in words, for a request that was meant to decode as `kind`."""
    match = _AT.match(str(error))
    what, path = (match["what"], match["path"] or "") if match else (str(error), "")
    if unknown := _UNKNOWN.match(what):
        return _unknown(unknown["field"], path, kind)
    subject = f"`{path.lstrip('.')}`" if path else "the request"
    if enum := _ENUM.match(what):
        return f"{subject} cannot be {enum['value']}{_choices(kind, path)}"
    return _what(what, subject, kind)
