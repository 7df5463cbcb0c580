"""Whether a scenario's stack stayed the same stack while it ran.

A scenario measures one run of the processes it started on: a service that dies under it (and is
started again by `velkin up`) makes the figures those of two runs. With the controller SIGKILLed
mid Task 3, the new controller held the arm, and `velkin scenario task3` exited 0 with
`came_to_rest: true` and 107 mm/s RMS. The watch notes each service's liveliness token and
process id at the start, and says what changed: a token that went away or a new one, a process
id that changed, a process that no longer answers.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from types import TracebackType

import zenoh

from velkin.schemas.base import alive_pattern, parse_alive_key
from velkin.schemas.lifecycle import ProcessRequest, process_endpoint
from velkin.transport.rpc import NoReply, RemoteError, call
from velkin.transport.streams import LIVELINESS, alive_tokens

PROCESS_TIMEOUT_S = 2.0
#: How long to ask whether a token that went away is still up.
TOKEN_TIMEOUT_S = 1.0


class StackFailed(RuntimeError):
    """The stack changed under the run; the text says how, in one line."""


class StackWatch:
    """The services' tokens and process ids from the start of a run; `check()` raises
    StackFailed when any changed since."""

    def __init__(self, session: zenoh.Session, namespace: str, services: Sequence[str]) -> None:
        self.session, self.namespace, self.services = session, namespace, tuple(services)
        self._lock = threading.Lock()
        self._changes: list[str] = []
        self._gone: list[tuple[str, str]] = []  # (service, session id) whose token went away
        self._started = {service: self._process(service) for service in self.services}
        self._sessions = {service: session_id for service, (session_id, _) in self._started.items()}
        with LIVELINESS:
            self._subscriber = session.liveliness().declare_subscriber(
                alive_pattern(namespace), self._on_token
            )

    def _process(self, service: str) -> tuple[str, int]:
        """(session id, pid) of the service's process."""
        try:
            info = call(
                self.session,
                self.namespace,
                process_endpoint(service),
                ProcessRequest(),
                timeout_s=PROCESS_TIMEOUT_S,
            )
        except (NoReply, RemoteError) as error:
            raise StackFailed(f"the {service} does not answer {service}/process: {error}") from None
        return info.session, info.pid

    def _on_token(self, sample: zenoh.Sample) -> None:
        service, session_id = parse_alive_key(str(sample.key_expr), self.namespace)
        if service not in self._sessions or session_id is None:
            return
        known = self._sessions[service]
        if sample.kind == zenoh.SampleKind.DELETE and session_id == known:
            with self._lock:
                self._gone.append((service, session_id))
        elif sample.kind == zenoh.SampleKind.PUT and session_id != known:
            with self._lock:
                self._changes.append(f"a new {service} started (session {session_id}, not {known})")

    def _still_gone(self, service: str, session_id: str) -> bool:
        """Whether a token whose going was seen is still gone. A peer that dies takes with it the
        tokens this session learnt through it: with the controller SIGKILLed, the kinematics
        service's token went away here too, though that service ran on unmoved."""
        up = alive_tokens(self.session, self.namespace, service, timeout_s=TOKEN_TIMEOUT_S)
        return (service, session_id) not in up

    def check(self) -> None:
        """Raise StackFailed when a service's token or process changed, or it stopped
        answering, since the start."""
        with self._lock:
            changes, gone = list(self._changes), list(self._gone)
        for service, session_id in gone:
            if self._still_gone(service, session_id):
                changes.insert(
                    0, f"the {service}'s liveliness token went away (session {session_id})"
                )
            else:
                with self._lock:
                    self._gone.remove((service, session_id))
        if not changes:
            for service, (_, pid) in self._started.items():
                try:
                    _, now = self._process(service)
                except StackFailed as error:
                    changes.append(str(error))
                    continue
                if now != pid:
                    changes.append(f"the {service}'s process id changed ({pid}, now {now})")
        if changes:
            raise StackFailed(f"the stack failed under the run: {'; '.join(changes)}")

    def close(self) -> None:
        with LIVELINESS:
            self._subscriber.undeclare()  # type: ignore[no-untyped-call]

    def __enter__(self) -> StackWatch:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()
