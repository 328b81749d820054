"""Test set-up: DDS stays on the loopback, each run gets its own ROS_DOMAIN_ID, each
test its own rclpy Context, and every process a test starts is stopped after it."""

import fcntl
import os
import random
import tempfile

import pytest

#: The lock files of the domain ids this run holds, kept open until it ends.
_HELD: list = []


def claim_domain_id() -> str:
    """A ROS_DOMAIN_ID no other heli test run on this machine holds: each run locks
    one (flock on a file per id, released when the run ends), starting at a random
    id so that runs rarely even try the same one; a test that flies graphs side by
    side claims more."""
    if os.environ.get("HELI_TEST_DOMAIN_ID"):
        return os.environ["HELI_TEST_DOMAIN_ID"]
    start = random.Random(os.getpid()).randint(1, 100)
    for i in range(100):
        domain = 1 + (start + i) % 100
        path = os.path.join(tempfile.gettempdir(), f"heli-test-domain-{domain}.lock")
        handle = open(path, "w")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        _HELD.append(handle)  # held (locked) until this process exits
        return str(domain)
    raise RuntimeError("every ROS_DOMAIN_ID 1-100 is held by another heli test run")


def pytest_configure(config):
    """Before the test modules (and rclpy) are imported: discovery on this machine
    only, and a domain of our own so that parallel runs (or a user's nodes) never
    cross ours."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ["ROS_DOMAIN_ID"] = claim_domain_id()
    os.environ.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")


@pytest.fixture
def ros():
    """A PrivateContext of the test's own (heli_common.runtime), with an EventsExecutor.
    After the test every node made there or added to the executor is destroyed: a node
    left alive would stay matched in DDS and count as a reader or writer in the tests
    that follow."""
    from heli_common.runtime import PrivateContext

    with PrivateContext() as private:
        yield private


@pytest.fixture
def context(ros):
    """The test's own rclpy Context (ros), shut down after it."""
    return ros.context


@pytest.fixture
def executor(ros):
    """The EventsExecutor of the test's Context (ros)."""
    return ros.executor


@pytest.fixture
def processes():
    """A list to put started NodeProcesses in; all are stopped after the test
    (SIGINT, then SIGKILL after a grace period)."""
    from heli_bringup import processes as procs

    started = []
    yield started
    procs.stop(started, grace=5.0)
