"""A request that is not JSON is refused saying so, and names NaN and Infinity only where the
payload holds one (for `hello` the error had talked of NaN and Infinity)."""

from __future__ import annotations

import pytest

from velkin.schemas.kinematics import JacobianRequest
from velkin.transport.rpc import ServiceError, decode_request


@pytest.mark.parametrize(
    ("payload", "says_nan"),
    [(b"hello", False), (b'{"q": [NaN, 1, 2]}', True), (b'{"q": [-Infinity, 1, 2]}', True)],
)
def test_a_request_that_is_not_json_says_why(payload: bytes, says_nan: bool) -> None:
    with pytest.raises(ServiceError) as refused:
        decode_request(payload, JacobianRequest)
    text = str(refused.value)
    assert text.startswith("request is not valid JSON")
    assert ("NaN and Infinity are not JSON numbers" in text) == says_nan
