"""`velkin call KEY [FIELD=VALUE ... | JSON]`: send one request and print the reply.

KEY is below the namespace, e.g. `kinematics/jacobian`. The body is either one JSON object, or
FIELD=VALUE pairs where VALUE is JSON (1.5, true, [1, 2, 3]), comma-separated numbers (0.3,1.2,1)
or comma-separated words (vx,vy,vz):

    velkin call kinematics/jacobian q=0.3,1.2,1.0
    velkin call kinematics/inverse_velocity q=0,1.57,1 velocity=0,0.2,0 method=exact
    velkin call controller/end_effector_velocity '{"vx": 0, "vy": 0.2, "vz": 0}'
    velkin call kinematics/jacobian q=0,0,0,-1.5,0,1.5,0 axes=vx,vy,vz   # on a 7-joint arm

It exits 0 on a reply, 1 on an error reply (printed to stderr), 3 when nothing answers.
"""

from __future__ import annotations

import argparse
import difflib
import json
import math
import sys
from typing import Any

import zenoh

from velkin.process import StartupError
from velkin.schemas import ENDPOINTS
from velkin.transport.namespaces import follow_the_stack
from velkin.transport.rpc import NoReply, call_raw, error_text
from velkin.transport.session import (
    START_A_ROUTER,
    ZenohOptions,
    add_zenoh_arguments,
    open_session,
    zenoh_options,
)
from velkin.transport.streams import stacks_elsewhere, wait_for_services


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def _value(field: str, text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        pass
    if "," in text:
        parts = text.split(",")
        numbers = [_number(part) for part in parts]
        if all(n is None for n in numbers):
            return parts  # words: axes=vx,vy,vz
        if bad := next((p for p, n in zip(parts, numbers, strict=True) if n is None), None):
            raise ValueError(f"{field}: {bad.strip()!r} is not a number (in {text!r})")
        return numbers
    return text


def _check_finite(value: Any, where: str) -> None:
    """JSON has no NaN or infinity (Python's json would send them as NaN and Infinity, which
    no JSON parser takes): refuse them here, naming the field."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{where}: {value} is not a finite number (JSON has no NaN or infinity)")
    if isinstance(value, list):
        for i, item in enumerate(value):
            _check_finite(item, f"{where}[{i}]")
    elif isinstance(value, dict):
        for key, item in value.items():
            _check_finite(item, f"{where}.{key}" if where else str(key))


def request_body(arguments: list[str]) -> bytes:
    """The JSON request from the command line's words."""
    if len(arguments) == 1 and arguments[0].lstrip().startswith("{"):
        body: Any = json.loads(arguments[0])
        _check_finite(body, "")
        return json.dumps(body).encode()
    body = {}
    for argument in arguments:
        field, sep, text = argument.partition("=")
        if not sep or not field:
            raise ValueError(f"{argument!r} is neither FIELD=VALUE nor a JSON object")
        body[field] = _value(field, text)
    _check_finite(body, "")
    return json.dumps(body).encode()


def _scalar(value: Any) -> bool:
    return not isinstance(value, dict | list)


def pretty(value: Any, indent: str = "") -> str:
    """JSON as a person reads it: an object a key a line, a list of numbers on one line, a
    matrix a row a line (a 6x3 Jacobian took 38 lines with json's indent)."""
    inner = indent + "  "
    if isinstance(value, dict) and value:
        items = [f"{inner}{json.dumps(k)}: {pretty(v, inner)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + f"\n{indent}}}"
    if isinstance(value, list) and value and not all(_scalar(v) for v in value):
        return "[\n" + ",\n".join(inner + pretty(v, inner) for v in value) + f"\n{indent}]"
    return json.dumps(value, separators=(", ", ": "))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("key", help="the queryable below the namespace, e.g. kinematics/jacobian")
    parser.add_argument(
        "body", nargs="*", default=[], help="FIELD=VALUE pairs, or one JSON object (optional)"
    )
    parser.add_argument(
        "--timeout-s", type=float, default=5.0, help="seconds to wait (default: %(default)s)"
    )
    add_zenoh_arguments(parser)


def check_key(key: str) -> None:
    """Refuse at once a key no velkin service answers, saying what it may have meant and which
    keys its service has (a typo waited the whole timeout, then asked whether the service ran)."""
    known = [endpoint.key for endpoint in ENDPOINTS]
    if key in known:
        return
    service = key.split("/", maxsplit=1)[0]
    guess = difflib.get_close_matches(key, known, n=1)
    hint = f"did you mean {guess[0]}? " if guess else ""
    same = [k for k in known if k.split("/")[0] == service]
    keys = f"{service} answers {', '.join(same)}" if same else f"the keys: {', '.join(known)}"
    raise ValueError(f"no velkin service answers {key}; {hint}{keys}")


def not_reached(session: zenoh.Session, options: ZenohOptions) -> str:
    """Why nothing answered when this session reached no router and no peer at all."""
    if list(session.info.routers_zid()) or list(session.info.peers_zid()):
        return ""
    return f"; nothing was reached at {options.reaches()}: {START_A_ROUTER}"


def main(args: argparse.Namespace) -> int:
    options = zenoh_options(args)
    check_key(args.key)
    body = request_body(args.body)
    try:
        session = open_session(options)
    except StartupError as error:  # a client that reaches no router: nothing answers
        print(f"velkin call: {error}", file=sys.stderr)
        return 3
    with session:
        options = follow_the_stack(session, options)
        try:
            wait_for_services(
                session, options.namespace, [args.key.split("/")[0]], timeout_s=args.timeout_s
            )
            ok, reply = call_raw(
                session, f"{options.namespace}/{args.key}", body, timeout_s=args.timeout_s
            )
        except (NoReply, TimeoutError) as error:
            elsewhere = stacks_elsewhere(session, options.namespace)
            hint = f"; {elsewhere}" if elsewhere else not_reached(session, options)
            print(f"velkin call: {error}{hint}", file=sys.stderr)
            return 3
    if not ok:
        print(f"error: {error_text(reply)}", file=sys.stderr)
        return 1
    print(pretty(json.loads(reply)))
    return 0
