"""No lurch after a stall: the gateway process is suspended (SIGSTOP, as a closing laptop lid
does) while AUTO drives a robot that runs on its own clock behind a serial port.  The robot's
DRIVE watchdog stops it; when the gateway wakes, AUTO must not resume the stale command — it
falls back to IDLE (the operator has to ask again) and the motors stay at rest."""
from __future__ import annotations

import os
import signal
import time

import pytest
from linksupport import PtyRobot, wait_for

from backend.control import Mode
from backend.process import BackendProcess

pytestmark = pytest.mark.skipif(os.name != "posix", reason="SIGSTOP and ptys are POSIX")


def test_suspended_gateway_wakes_without_a_lurch(tmp_path):
    robot = PtyRobot(tmp_path / "robot", speed=1.0)   # real time: its 500 ms watchdog is real
    backend = BackendProcess()
    try:
        session = backend.connect(f"serial://{tmp_path / 'robot'}", speed=1)
        events = []
        session.events.subscribe(events.append)
        wait_for(
            lambda: session.snapshot(points=False).perception is not None,
            timeout=20,
            what="perception",
        )
        session.arbiter.engage_auto(session.link.clock())
        firmware = robot.robot.firmware
        wait_for(lambda: firmware.motor_left > 60 and firmware.motor_right > 60, timeout=20,
                 what="the robot driving in AUTO")

        os.kill(backend.pid, signal.SIGSTOP)
        try:
            time.sleep(3.0)
            # The robot's own watchdog stopped it while nobody commanded.
            assert firmware.motor_left == firmware.motor_right == 0
        finally:
            os.kill(backend.pid, signal.SIGCONT)

        woke = time.monotonic()
        peak = 0
        while time.monotonic() - woke < 1.5:   # the motors after waking, every 5 ms
            peak = max(peak, abs(firmware.motor_left), abs(firmware.motor_right))
            time.sleep(0.005)
        assert peak == 0, f"the motors lurched to PWM {peak} after the gateway woke"
        snap = wait_for(
            lambda: (s := session.snapshot(points=False)).mode is Mode.IDLE and s,
            timeout=5,
            what="AUTO handing back to the operator",
        )
        assert snap.drive.is_stop
        texts = [e.text for e in events]
        assert any(
            "no command for" in t or "watchdog" in t or "gateway link lost" in t for t in texts
        ), texts[-10:]
    finally:
        backend.close()
        robot.close()
