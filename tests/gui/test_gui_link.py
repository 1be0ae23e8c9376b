"""Link state in the window: loss is shown (with how long), reconnection is shown, and the
view comes back; several robots are listed and selectable."""

from __future__ import annotations

from guisupport import PtyRobot, connect_sim, snapshot


def test_serial_link_loss_is_shown_and_recovered(qtbot, window, tmp_path):
    robot = PtyRobot(tmp_path / "robot")
    try:
        window.connect_robot(f"serial://{robot.path}")
        qtbot.waitUntil(lambda: window.connection.state.text() == "connected", timeout=10000)
        qtbot.waitUntil(lambda: window.view3d.point_count > 0, timeout=20000)
        name = window.terminal.selected
        assert window.connection.robot.currentText() == name

        robot.vanish()  # the HC-05 drops out: the port disappears
        qtbot.waitUntil(
            lambda: window.connection.state.text().startswith(("link lost", "reconnecting")),
            timeout=10000,
        )
        qtbot.waitUntil(
            lambda: window.connection.state.text().startswith("reconnecting"), timeout=10000
        )
        assert "color: #ff" in window.connection.state.styleSheet()  # shown as a warning, not as OK
        assert any("lost" in line for line in window.log.lines())

        points_before = snapshot(window).stats.points
        robot.open()  # back in range: a new pty behind the same path
        qtbot.waitUntil(lambda: window.connection.state.text() == "connected", timeout=15000)
        qtbot.waitUntil(lambda: snapshot(window).stats.points > points_before + 20, timeout=20000)
        assert window.terminal.selected == name  # the same session carried on
        assert any("reconnected" in line for line in window.log.lines())
    finally:
        robot.close()


def test_silent_robot_shows_seconds_since_the_last_frame(qtbot, window, tmp_path):
    robot = PtyRobot(tmp_path / "robot")
    try:
        window.connect_robot(f"serial://{robot.path}")
        qtbot.waitUntil(lambda: window.connection.state.text() == "connected", timeout=10000)
        robot.go_silent()  # out of radio range: the port stays, the frames stop
        qtbot.waitUntil(
            lambda: window.connection.state.text().startswith("link lost "), timeout=10000
        )
        first = float(window.connection.state.text().split()[2])
        assert first >= 1.5  # the session's silence threshold
        qtbot.waitUntil(
            lambda: float(window.connection.state.text().split()[2]) >= first + 0.3, timeout=5000
        )
        assert window.link_status.text().endswith(window.connection.state.text())
        robot.go_silent(False)
        qtbot.waitUntil(lambda: window.connection.state.text() == "connected", timeout=10000)
    finally:
        robot.close()


def test_closed_sim_link_is_reopened_by_auto_reconnect(qtbot, window):
    session = connect_sim(qtbot, window)
    session.link.close()  # the link ends under the terminal (not a user disconnect)
    qtbot.waitUntil(
        lambda: any("reconnecting in" in line for line in window.log.lines()), timeout=10000
    )
    qtbot.waitUntil(lambda: window.terminal.current() is not None
                    and window.terminal.current().session is not session, timeout=15000)
    qtbot.waitUntil(lambda: window.connection.state.text() == "connected", timeout=10000)
    new = window.terminal.current().session
    qtbot.waitUntil(lambda: new.snapshot().stats.points > 0, timeout=20000)


def test_two_robots_are_listed_and_selectable(qtbot, window):
    first = connect_sim(qtbot, window, "sim://demo")
    second = connect_sim(qtbot, window, "sim://demo", seed=3)
    assert first.name != second.name
    names = [window.connection.robot.itemText(i) for i in range(window.connection.robot.count())]
    assert names == [first.name, second.name]
    assert window.terminal.selected == second.name  # the newest is shown
    window.connection.robot.setCurrentText(first.name)
    qtbot.waitUntil(lambda: window.terminal.selected == first.name, timeout=2000)
    qtbot.waitUntil(lambda: window.link_status.text().startswith(first.name + ":"), timeout=5000)
    window.connection.disconnect_button.click()
    qtbot.waitUntil(lambda: window.connection.robot.count() == 1, timeout=5000)
    assert window.terminal.selected == second.name


def test_bad_uri_is_one_clear_line_and_no_robot(qtbot, window):
    window.connection.uri.setEditText("bogus://nowhere")
    window.connection.connect_button.click()
    qtbot.waitUntil(
        lambda: any("cannot connect bogus://nowhere" in line for line in window.log.lines()),
        timeout=5000,
    )
    line = next(line for line in window.log.lines() if "cannot connect" in line)
    assert "unknown link type" in line and "Traceback" not in line
    assert window.terminal.robots == {} and window.connection.robot.count() == 0
    window.connection.uri.setEditText(f"serial://{window.settings._q.fileName()}.missing")
    window.connection.connect_button.click()
    qtbot.waitUntil(
        lambda: sum("cannot connect" in line for line in window.log.lines()) == 2, timeout=5000
    )
    assert window.terminal.robots == {}


def test_uri_box_names_the_link_being_connected_not_a_recent_one(qtbot, tmp_path):
    from app.settings import Settings
    from app.window import MainWindow

    settings = Settings(str(tmp_path / "terminal.ini"))
    settings.remember_link("serial:///dev/ttyUSB7")       # what an earlier run used
    w = MainWindow(settings=settings)
    qtbot.addWidget(w)
    w.show()
    assert w.connection.uri.currentText() == "serial:///dev/ttyUSB7"  # offered first …
    connect_sim(qtbot, w, "sim://demo")
    assert w.connection.uri.currentText() == "sim://demo"          # … but the box shows what runs
    w.close()
