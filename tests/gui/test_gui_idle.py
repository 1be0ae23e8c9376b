"""The terminal draws only when there is something new: a robot that sends nothing costs no
repaints (software GL drew 30 frames a second of an unchanged picture, 70–97 % of a core),
the picture holds while the link is down, and new data, ageing points and the user's options
are drawn."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from app.frames import FrameSettings
from app.scene import AGEING_REDRAW_S, QUIET_LOOK_S, STATUS_PERIOD_S, SceneGate
from backend.geometry import Mount
from backend.links import LinkState
from backend.points import PointSet
from bench.streams import write_capture


def test_a_robot_that_sends_nothing_new_is_not_redrawn(qtbot, window, tmp_path):
    capture = tmp_path / "short.mscap"
    write_capture(str(capture), 4.0)
    window.connect_robot(f"replay://{capture}?speed=2")
    qtbot.waitUntil(lambda: window.terminal.current() is not None, timeout=15000)
    session = window.terminal.current().session
    qtbot.waitUntil(
        lambda: not session.link.running and window.view3d.point_count > 0, timeout=20000
    )
    qtbot.wait(700)  # the last frames drawn, the gate gone quiet
    swaps = []
    window.view3d.gl.frameSwapped.connect(lambda: swaps.append(1))
    scenes, frames, points = window.scenes_drawn, window.frames_drawn, window.view3d.point_count
    qtbot.wait(1500)
    assert window.scenes_drawn == scenes and swaps == []  # nothing new: nothing uploaded or painted
    # the status, a few times a second
    assert window.frames_drawn - frames <= 1.5 / QUIET_LOOK_S + 1
    assert window.view3d.point_count == points > 0  # the picture holds
    window.view3d._color_by.setCurrentIndex(1)  # the user changes how it is drawn: redrawn
    qtbot.waitUntil(lambda: window.scenes_drawn > scenes, timeout=3000)
    qtbot.waitUntil(lambda: bool(swaps), timeout=3000)
    qtbot.wait(500)
    assert window.scenes_drawn <= scenes + 2


class FakeSession:
    """What SceneGate reads of a session: snapshots with counters, a link state and points."""

    def __init__(self):
        self.mount = Mount()
        self.t, self.points_stored, self.state, self.since = 10.0, 100, LinkState.CONNECTED, 0.0
        self.perception = None
        self.full_snapshots = 0
        self.max_age_asked: list[float] = []

    def snapshot(self, points=True, max_age=None, max_points=None):
        pts = None
        if points:
            self.full_snapshots += 1
            self.max_age_asked.append(max_age)
            n = 50
            pts = PointSet(np.zeros((n, 3), np.float32), np.linspace(self.t - 15.0, self.t, n),
                           np.zeros(n, np.uint32), np.zeros(n, np.uint8))
        return SimpleNamespace(
            t=self.t, pose=(0.0, 0.0, 0.0), points=pts, planar=None, perception=self.perception,
            stats=SimpleNamespace(points=self.points_stored, planar_scans=0),
            config=SimpleNamespace(applied=None, applied_id=None, pending={}),
            link_state=self.state, since_last_frame_s=self.since)


def test_the_gate_builds_a_frame_only_for_something_new():
    session, clock = FakeSession(), [0.0]
    gate = SceneGate("r", session, clock=lambda: clock[0])
    settings = FrameSettings()
    first = gate(settings)
    assert first is not None and session.full_snapshots == 1
    clock[0] += 0.01
    assert gate(settings) is None  # unchanged, and a status frame went out just now
    clock[0] += STATUS_PERIOD_S
    again = gate(settings)
    assert again.xyz is first.xyz and session.full_snapshots == 1  # the same arrays: not redrawn
    session.points_stored += 30  # a slice arrived
    clock[0] += 0.04
    new = gate(settings)
    assert new.xyz is not first.xyz and session.full_snapshots == 2
    clock[0] += 0.04
    gate(settings)
    assert gate(FrameSettings(color_by="range")).xyz is not new.xyz  # the user's options: rebuilt


def test_ageing_redraws_on_a_live_link_at_most_once_a_second_and_holds_when_it_is_down():
    session, clock = FakeSession(), [0.0]
    gate = SceneGate("r", session, clock=lambda: clock[0])
    settings = FrameSettings()  # 20 s decay; the oldest point is 15 s old: it leaves in 5 s
    gate(settings)
    builds = session.full_snapshots
    for _ in range(40):  # 4 s of link time with nothing new: nothing has aged out yet
        session.t += 0.1
        clock[0] += 0.1
        gate(settings)
    assert session.full_snapshots == builds
    for _ in range(30):  # 3 s more: points age out; redrawn for that at most once a second
        session.t += 0.1
        clock[0] += 0.1
        gate(settings)
    assert 1 <= session.full_snapshots - builds <= 3 / AGEING_REDRAW_S + 1
    session.state, builds = LinkState.LOST, session.full_snapshots  # silent: the picture holds
    for _ in range(50):
        session.t += 0.1
        session.since += 0.1
        clock[0] += 0.1
        gate(settings)
    assert session.full_snapshots == builds
    gate.invalidate()  # a rebuild while the link is down keeps the decay window at the last frame
    clock[0] += QUIET_LOOK_S
    gate(settings)
    assert session.max_age_asked[-1] == settings.decay_s + session.since
