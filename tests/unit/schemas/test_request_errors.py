"""A bad request's error reply names the field first and says, in JSON's words, what the field
takes: every request kind velkin serves, through the same decode its services use. (The services'
own tests send such requests over Zenoh to the real processes:
tests/stack/services/test_services.py,
tests/unit/kinematics/test_kinematics_service.py.)"""

from __future__ import annotations

from typing import Any

import msgspec
import pytest

from velkin.schemas import ENDPOINTS
from velkin.schemas.base import Endpoint
from velkin.schemas.controller import GainsRequest, ModeRequest
from velkin.schemas.kinematics import JacobianRequest
from velkin.transport.rpc import ServiceError, decode_request


def _refusal(data: bytes, kind: type) -> str:
    with pytest.raises(ServiceError) as caught:
        decode_request(data, kind)
    return str(caught.value)


@pytest.mark.parametrize("endpoint", ENDPOINTS, ids=lambda e: e.key)
def test_an_unknown_field_is_answered_with_the_fields_the_request_takes(
    endpoint: Endpoint[Any, Any],
) -> None:
    refusal = _refusal(b'{"no_such_field": 1}', endpoint.request)
    assert "unknown field `no_such_field`" in refusal
    fields = endpoint.request.__struct_fields__
    assert refusal.endswith(f"takes: {', '.join(fields)}" if fields else "takes no fields")


@pytest.mark.parametrize(
    ("data", "kind", "refusal"),
    [
        (b'{"kq": [1, 2, 3]}', GainsRequest, "unknown field `kq`: did you mean `kp`?"),
        (b'{"kp": "60,20,5"}', GainsRequest, "`kp` must be an array or null, not a string"),
        (b'{"kp": [60, true]}', GainsRequest, "`kp[1]` must be a number, not true or false"),
        (b'{"kp": [-1, 2, 3]}', GainsRequest, "`kp[0]` must be a number at least 0.0"),
        (b"[1, 2, 3]", JacobianRequest, "the request must be an object, not an array"),
        (b'{"q": [1, 2, 3], "axes": []}', JacobianRequest, "`axes` must have at least 1 entry"),
        (
            b'{"mode": "dance"}',
            ModeRequest,
            "`mode` cannot be 'dance': it must be one of end_effector_velocity, joint_position,"
            " joint_velocity, stop",
        ),
        (b'{"q": [1, 2, 3], "axes": ["vx", "vv"]}', JacobianRequest, "`axes[1]` cannot be 'vv'"),
    ],
)
def test_a_bad_field_is_named_with_what_it_takes(data: bytes, kind: type, refusal: str) -> None:
    assert refusal in _refusal(data, kind)


def test_a_refusal_never_shows_msgspec_s_own_notation() -> None:
    """`$.kp[0]` and backquoted Python type names are msgspec's, not the client's."""
    for data in (b'{"kp": [1, "a"]}', b'{"kp": {}}', b'{"kp": [1e9]}'):
        refusal = _refusal(data, GainsRequest)
        assert "$." not in refusal
        assert "`float`" not in refusal
        assert "Expected" not in refusal


def test_a_message_msgspec_may_add_later_still_reaches_the_client() -> None:
    """A validation message the translation does not know is passed on, with its field."""
    from velkin.transport.request_errors import explain

    error = msgspec.ValidationError("Something new - at `$.kp[2]`")
    assert explain(error, GainsRequest) == "`kp[2]`: Something new"
