"""Ctrl+C and SIGTERM in the launching terminal: the real app (a subprocess on this X server)
e-stops its robot — the ESTOP frame reaches a robot on TCP before the link closes —, saves
its settings, prints one line and exits 0. Ctrl+C reaches the whole foreground process group
(with --backend-process, the backend child too), so it is sent to the group here."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

from backend import protocol as p


class FakeRobot:
    """A TCP robot that only listens: it collects what the terminal sends until it hangs up."""

    def __init__(self):
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.received = bytearray()
        self.hung_up = threading.Event()
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        self.server.settimeout(60)
        try:
            conn, _ = self.server.accept()
        except OSError:
            return
        with conn:
            while data := conn.recv(4096):
                self.received += data
        self.hung_up.set()

    def messages(self):
        return p.decode(bytes(self.received))

    def close(self):
        self.server.close()


def wait_for(predicate, timeout_s, proc):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.05)
    return False


@pytest.mark.parametrize("signum,to_group,extra", [
    (signal.SIGINT, True, []),                       # Ctrl+C
    (signal.SIGTERM, False, []),                     # kill PID
    (signal.SIGINT, True, ["--backend-process"]),    # Ctrl+C reaches the backend child as well
], ids=["ctrl-c", "sigterm", "ctrl-c-backend-process"])
def test_signal_closes_the_terminal_cleanly(signum, to_group, extra, tmp_path):
    robot = FakeRobot()
    env = dict(os.environ, HOME=str(tmp_path), XDG_CONFIG_HOME=str(tmp_path))  # own QSettings
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.main", "--link", f"tcp://127.0.0.1:{robot.port}", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
    )  # a process group of its own, as in a shell
    try:
        # A heartbeat on the wire: the session has started (the gateway knows it).
        started = wait_for(
            lambda: any(isinstance(m, p.Heartbeat) for m in robot.messages()), 60, proc
        )
        assert started, proc.communicate(timeout=10)
        if to_group:
            os.killpg(proc.pid, signum)
        else:
            proc.send_signal(signum)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
        robot.close()
    assert proc.returncode == 0, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"mirrorscan: {signum.name}: "), err
    assert robot.hung_up.wait(5)
    # The robot was stopped before the link closed.
    assert p.EStop(1) in robot.messages()
    # The layout was saved on the way out (the window's geometry is written only on close).
    conf = (tmp_path / "mirrorscan" / "terminal.conf").read_text()
    assert "geometry=" in conf and "tcp://127.0.0.1" in conf
