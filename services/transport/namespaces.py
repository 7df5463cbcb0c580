"""Which namespace a process works in where none was given (neither --namespace nor
$VELKIN_NAMESPACE): a process that runs an arm takes the robot's name, so that `velkin up
--robot panda` runs and records under panda/; a client or an observer started on its own takes
the namespace of the one stack it finds. docs/protocol.md says the rule.
"""

from __future__ import annotations

import dataclasses
import logging
import re

import zenoh

from velkin.schemas.base import DEFAULT_NAMESPACE
from velkin.transport.session import ZenohOptions, open_session
from velkin.transport.streams import stack_namespaces

log = logging.getLogger("velkin.transport")


def robot_namespace(robot_name: str) -> str:
    """The namespace of an arm's stack: its name as one key chunk (lower case; anything but
    letters, digits, `_` and `-` made `_`), rrbot for a name with none of those."""
    return re.sub(r"[^a-z0-9_-]+", "_", robot_name.lower()).strip("_") or DEFAULT_NAMESPACE


def for_robot(options: ZenohOptions, robot_name: str) -> ZenohOptions:
    """`options` for a process that runs the arm `robot_name`: under the robot's namespace
    unless one was given."""
    if options.namespace_given:
        return options
    return dataclasses.replace(options, namespace=robot_namespace(robot_name), namespace_given=True)


def follow_the_stack(
    session: zenoh.Session, options: ZenohOptions, *, timeout_s: float = 1.0
) -> ZenohOptions:
    """A client's options under the stack it finds, where no namespace was given (neither
    --namespace nor $VELKIN_NAMESPACE): the one namespace a simulator runs under, so that
    `velkin teleop` finds the stack `velkin up --robot panda` started under panda/. Where one
    runs under the default namespace, or several run, or none within timeout_s, the options
    stay as they are (and the client's wait says where stacks run)."""
    if options.namespace_given:
        return options
    found = stack_namespaces(session, within_s=timeout_s)  # a new session may not see them at once
    if len(found) != 1 or found[0] == options.namespace:
        return options
    log.info("no --namespace: following the stack under %s/", found[0])
    return dataclasses.replace(options, namespace=found[0], namespace_given=True)


def observed_namespace(options: ZenohOptions) -> str:
    """An observer's namespace (a recorder's, a Foxglove server's started on their own): the one
    given, else the stack's it finds (follow_the_stack) through a session of its own, since
    what it records or serves is named before its own session opens."""
    if options.namespace_given:
        return options.namespace
    with open_session(options) as session:
        return follow_the_stack(session, options).namespace
