"""The Robot panel: it shows the profile the shown robot uses, and an edited profile applied
there reaches perception, the limits and the views."""
from __future__ import annotations

from guisupport import connect_sim, snapshot
from PySide6 import QtCore


def test_the_robot_panel_applies_an_edited_profile(qtbot, window, tmp_path):
    session = connect_sim(qtbot, window)
    panel = window.profile_panel
    assert panel.name_label.text() == "sim: demo"                 # the scene's robot
    assert panel.spins["width_m"].value() == 0.30
    panel.spins["width_m"].setValue(0.52)
    panel.spins["min_clearance_m"].setValue(0.15)
    panel.spins["limits.max_speed_mm_s"].setValue(180)
    qtbot.mouseClick(panel.apply_button, QtCore.Qt.LeftButton)
    qtbot.waitUntil(lambda: session.perception.params.robot_width_m == 0.52, timeout=5000)
    assert session.perception.params.side_margin_m == 0.15
    assert session.arbiter.limits.max_speed_mm_s == 180
    assert session.profile.width_m == 0.52 and "0.52" in panel.status.text()
    rect = window.topview._robot.rect()                           # the body drawn follows
    assert (round(rect.width(), 3), round(rect.height(), 3)) == (0.52, 0.35)
    qtbot.waitUntil(lambda: snapshot(window).perception is not None
                    and snapshot(window).perception.params.robot_width_m == 0.52, timeout=5000)
    # the event reaches the log through the GUI's event queue: it may come a frame later
    qtbot.waitUntil(lambda: any("robot profile" in line for line in window.log.lines()),
                    timeout=5000)
    assert window.settings.robot_profile().width_m == 0.52      # remembered for real robots


def test_a_profile_file_that_cannot_be_used_is_shown_and_nothing_changes(qtbot, window, tmp_path):
    session = connect_sim(qtbot, window)
    bad = tmp_path / "bad.toml"
    bad.write_text("width_m = 'wide'\n")
    assert not window.profile_panel.load_file(str(bad))
    assert "width_m must be a finite number" in window.profile_panel.status.text()
    assert session.profile.width_m == 0.30
    good = tmp_path / "good.toml"
    good.write_text('name = "rover"\nwidth_m = 0.4\n')
    assert window.profile_panel.load_file(str(good))
    qtbot.waitUntil(lambda: session.profile.width_m == 0.4, timeout=5000)
    assert window.profile_panel.name_label.text() == "rover"
