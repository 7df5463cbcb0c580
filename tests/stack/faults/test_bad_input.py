"""Arbitrary bytes and arbitrary JSON at every queryable of every service: each gets a reply
(an error where the input is wrong) in its normal time, and every service keeps serving."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgspec
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from stacks import ask, start_observed_stack

from velkin.schemas import ENDPOINTS
from velkin.schemas.base import Endpoint
from velkin.stack.up import UpConfig
from velkin.transport.rpc import NoReply
from velkin.transport.session import open_session
from velkin.transport.streams import wait_for_services

# Its figures are rates or times in wall time: it runs alone, after the parallel tests.
pytestmark = pytest.mark.serial

SERVICES = ["sim", "kinematics", "controller", "recorder", "viewer"]
NORMAL_REPLY_S = 1.0  # every answer here takes a few milliseconds; a stuck one takes the timeout


@pytest.fixture(scope="module")
def full_stack(
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[tuple[UpConfig, zenoh.Session]]:
    tmp = tmp_path_factory.mktemp("fuzz")
    stack, up = start_observed_stack(tmp, record=tmp / "fuzz.mcap", rrd=tmp / "fuzz.rrd")
    with stack, open_session(up.options) as session:
        wait_for_services(session, up.namespace, SERVICES, timeout_s=30)
        yield up, session


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=12),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)


def near_valid(endpoint: Endpoint[Any, Any]) -> st.SearchStrategy[bytes]:
    """Objects with the request's own field names and arbitrary values: the checks past parsing."""
    fields = list(msgspec.structs.fields(endpoint.request))
    names = [f.name for f in fields] or ["field"]
    return st.dictionaries(st.sampled_from(names), json_values, max_size=len(names)).map(
        lambda body: json.dumps(body).encode()  # floats may come out as NaN or Infinity: bad JSON
    )


def payloads(endpoint: Endpoint[Any, Any]) -> st.SearchStrategy[bytes]:
    return st.one_of(
        st.binary(max_size=200),
        json_values.map(lambda value: json.dumps(value).encode()),
        near_valid(endpoint),
    )


@st.composite
def requests(draw: st.DrawFn) -> tuple[Endpoint[Any, Any], bytes]:
    endpoint = draw(st.sampled_from([e for e in ENDPOINTS if e.service in SERVICES]))
    return endpoint, draw(payloads(endpoint))


@settings(
    max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(request=requests())
def test_anything_gets_a_reply_in_its_normal_time(
    full_stack: tuple[UpConfig, zenoh.Session], request: tuple[Endpoint[Any, Any], bytes]
) -> None:
    up, session = full_stack
    endpoint, payload = request
    started = time.monotonic()
    try:
        ok, body = ask(session, up.namespace, endpoint.key, payload)
    except NoReply:
        pytest.fail(f"{endpoint.key} gave no reply to {payload[:80]!r}")
    took_s = time.monotonic() - started
    assert took_s < NORMAL_REPLY_S, f"{endpoint.key} took {took_s:.2f} s"
    if ok:
        msgspec.json.decode(json.dumps(body).encode(), type=endpoint.reply)  # a well-formed reply
    else:
        assert set(body) == {"error"}
        assert isinstance(body["error"], str)
        assert body["error"]


def test_every_service_still_serves_and_the_loop_still_runs(
    full_stack: tuple[UpConfig, zenoh.Session],
) -> None:
    up, session = full_stack
    ns = up.namespace
    for key in ("sim/status", "controller/status", "recorder/status", "viewer/status"):
        ok, body = ask(session, ns, key, {})
        assert ok, (key, body)
    ok, body = ask(session, ns, "kinematics/jacobian", {"q": [0.3, 1.2, 1.0]})
    assert ok, body
    before, deadline = ask(session, ns, "sim/status", {})[1]["periods"], time.monotonic() + 30
    while ask(session, ns, "sim/status", {})[1]["periods"] <= before:
        assert time.monotonic() < deadline, "the lockstep loop goes on"
        time.sleep(0.05)
    for log in Path(up.log_dir or ".").glob("*.log"):
        assert "Traceback" not in log.read_text(), f"an exception escaped in {log.name}"
