"""RobotSession, RemoteSession and FleetSession implement `backend.session.Session`, the
protocol the terminal is typed against: by member here, and structurally under mypy."""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from backend.fleet.client import FleetSession
from backend.process import RemoteSession
from backend.session import RobotSession, Session, SessionLink

ROOT = Path(__file__).resolve().parent.parent
SESSIONS = (RobotSession, RemoteSession, FleetSession)


def implements(robot: RobotSession, remote: RemoteSession, fleet: FleetSession) -> list[Session]:
    """Checked by mypy (test_the_sessions_satisfy_the_protocol_under_mypy), never called."""
    return [robot, remote, fleet]


def members(protocol: type) -> set[str]:
    return {name for name in vars(protocol) if not name.startswith("_")}


def provided(cls: type) -> set[str]:
    """What instances of `cls` have: its attributes, and the instance attributes it declares."""
    names = set(dir(cls))
    for klass in cls.__mro__:
        names |= set(getattr(klass, "__annotations__", {}))
    return names


def test_the_protocol_names_what_the_terminal_uses():
    assert members(Session) >= {"name", "mount", "profile", "events", "link", "arbiter",
                                "link_state", "start", "stop", "snapshot", "set_config",
                                "set_mount", "set_profile"}
    assert members(SessionLink) == {"uri", "running", "state", "clock"}


@pytest.mark.parametrize("cls", SESSIONS, ids=lambda c: c.__name__)
def test_each_session_has_every_member_of_the_protocol(cls):
    assert members(Session) - provided(cls) == set()


@pytest.mark.skipif(importlib.util.find_spec("mypy") is None, reason="mypy not installed")
def test_the_sessions_satisfy_the_protocol_under_mypy():
    proc = subprocess.run(
        [sys.executable, "-m", "mypy", "--follow-imports=silent", "--no-error-summary",
         str(Path(__file__).relative_to(ROOT))],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
