"""Waits on conditions, each with a deadline, for the tests that start real sessions and processes:
a subscriber or queryable known to a session (zenoh's matching status), a router that accepts
sessions, a line in a log. Never a fixed pause: on a loaded machine a pause is either too short
(the message is not there yet) or proves nothing (an absence seen too early)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable

import zenoh


def wait_until(condition: Callable[[], Any], timeout: float = 10.0, what: str = "the condition",
               period: float = 0.005, detail: Callable[[], str] | None = None) -> Any:
    """``condition()``'s first truthy value, polled every ``period`` s; AssertionError after ``timeout`` s,
    naming ``what`` and, when given, ``detail()`` (what was seen instead: a log's tail, a page's state)."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() >= deadline:
            seen = f": {detail()}" if detail is not None else ""
            raise AssertionError(f"{what}: not within {timeout:g} s{seen}")
        time.sleep(period)


def wait_subscribed(session: zenoh.Session, *keys: str, timeout: float = 10.0) -> None:
    """Until ``session`` knows a subscriber for each of ``keys`` (a publisher's matching status):
    a put from ``session`` on such a key now reaches it."""
    wait_matching(session.declare_publisher, keys, timeout, "a subscriber")


def wait_queryable(session: zenoh.Session, *keys: str, timeout: float = 10.0) -> None:
    """Until ``session`` knows a queryable for each of ``keys`` (a querier's matching status)."""
    wait_matching(session.declare_querier, keys, timeout, "a queryable")


def wait_matching(declare: Callable[[str], Any], keys: tuple[str, ...], timeout: float, what: str) -> None:
    """Until the matching status of a publisher or querier ``declare(key)`` says ``what`` (its
    counterpart) is known, for each of ``keys``; the probe is undeclared after each."""
    for key in keys:
        probe = declare(key)
        try:
            wait_until(lambda: probe.matching_status.matching, timeout, f"{what} of {key} seen from the session")
        finally:
            probe.undeclare()


def wait_router(endpoint: str, timeout: float = 30.0) -> None:
    """Until a router listening on ``endpoint`` accepts a client session."""
    from fleet.bus.session import open_client

    open_client([endpoint], timeout=timeout).close()


def wait_log(log: Path, text: str, timeout: float = 30.0) -> str:
    """The contents of ``log`` once it holds ``text``; the failure shows the log's tail."""
    return wait_until(lambda: log.is_file() and text in (content := log.read_text()) and content, timeout,
                      f"{text!r} in {log}", period=0.05,
                      detail=lambda: log.read_text()[-3000:] if log.is_file() else "(no log file)")


def send_until_marked(send: Callable[[], Any], marked: Callable[[], bool], timeout: float = 10.0,
                      period: float = 0.05) -> None:
    """For a check that something must NOT arrive: ``send()`` puts the samples under test and then a
    marker on the same session, again every ``period`` s until ``marked()`` says a marker arrived. A
    session's samples travel its link in order, and the marker's subscriber was declared after the
    others, so once a marker is in, any sample of that round that the router lets through is in too."""
    def round_trip() -> bool:
        send()
        return marked()
    wait_until(round_trip, timeout, "a marker sent after the samples under test", period)


def wait_declared(declarer: zenoh.Session, observer: zenoh.Session, key: str, timeout: float = 10.0) -> None:
    """Until what ``declarer`` declared so far (queryables, subscribers) has reached the router: a session's
    declarations travel in order, so a subscriber it declares now on ``key`` (one ``observer`` does not
    subscribe itself) seen from ``observer`` means the earlier ones are known (or were refused)."""
    probe = declarer.declare_subscriber(key, lambda sample: None)
    try:
        wait_subscribed(observer, key, timeout=timeout)
    finally:
        probe.undeclare()
