"""`velkin call`'s command line: what it refuses before sending, in one line naming the field."""

from __future__ import annotations

import json
import re
import subprocess
import time

import pytest
from stacks import run_velkin

from velkin.clients.call import pretty, request_body
from velkin.stack.launch import free_loopback_port


def run_call(*words: str) -> subprocess.CompletedProcess[str]:
    return run_velkin("call", *words)


def said(result: subprocess.CompletedProcess[str]) -> list[str]:
    return [line for line in result.stderr.splitlines() if line.startswith("velkin call")]


@pytest.mark.parametrize(
    ("words", "message"),
    [
        (["q=NaN,1,1"], "q[0]: nan is not a finite number"),
        (["q=1e400,1,1"], "q[0]: inf is not a finite number"),
        (["q=[1, 1e999, 0]"], "q[1]: inf is not a finite number"),
        (['{"q": [0, NaN, 1]}'], "q[1]: nan is not a finite number"),
        (["q=0.3,abc,1.0"], "q: 'abc' is not a number (in '0.3,abc,1.0')"),
        (["q"], "'q' is neither FIELD=VALUE nor a JSON object"),
    ],
)
def test_a_body_json_cannot_carry_is_refused_naming_the_field(
    words: list[str], message: str
) -> None:
    with pytest.raises(ValueError, match="^" + re.escape(message)):
        request_body(words)


def test_numbers_and_words_still_make_the_body() -> None:
    body = json.loads(request_body(["q=0.3,1.2,1", "axes=vx,vy", "method=exact", "n=2"]))
    assert body == {"q": [0.3, 1.2, 1.0], "axes": ["vx", "vy"], "method": "exact", "n": 2}
    assert json.loads(request_body([])) == {}


def test_the_command_says_it_in_one_line_and_exits_2() -> None:
    result = run_call("kinematics/jacobian", "q=NaN,1,1")
    assert result.returncode == 2
    assert said(result) == [
        "velkin call: q[0]: nan is not a finite number (JSON has no NaN or infinity)"
    ]


def test_with_no_arguments_only_the_key_is_required() -> None:
    result = run_call()
    assert result.returncode == 2
    assert "the following arguments are required: key\n" in result.stderr


def test_replies_print_a_matrix_a_row_a_line_and_stay_json() -> None:
    reply = {"jacobian": [[0.1 * i, -0.2, 1e-3] for i in range(6)], "q": [0.3, 1.2, 1.0], "e": {}}
    text = pretty(reply)
    assert json.loads(text) == reply
    lines = text.splitlines()
    assert len(lines) == 12  # {, "jacobian": [, 6 rows, ], "q": [...], "e": {}, }
    assert lines[2].strip() == "[0.0, -0.2, 0.001],"


def test_a_key_no_service_answers_is_refused_at_once_with_a_guess() -> None:
    started = time.monotonic()
    result = run_call("kinematics/jacobain", "q=0.3,1.2,1")
    assert result.returncode == 2
    assert time.monotonic() - started < 30, "no waiting for a timeout"
    [line] = said(result)
    assert "no velkin service answers kinematics/jacobain; did you mean kinematics/jacobian?" in (
        line
    )
    assert "kinematics answers kinematics/forward_position" in line


def test_with_no_router_it_says_so_in_one_line() -> None:
    nowhere = f"tcp/127.0.0.1:{free_loopback_port()}"
    as_client = run_call("controller/status", "--mode", "client", "--connect", nowhere)
    assert as_client.returncode == 3
    assert said(as_client) == [
        f"velkin call: cannot open a Zenoh session as a client: nothing listens at {nowhere}: "
        "start `velkin router` or `velkin up`"
    ]
    assert "Traceback" not in as_client.stderr
    as_peer = run_call("controller/status", "--connect", nowhere, "--timeout-s", "1")
    assert as_peer.returncode == 3
    [line] = said(as_peer)
    assert line.endswith(f"nothing was reached at {nowhere}: start `velkin router` or `velkin up`")
