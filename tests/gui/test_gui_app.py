"""The application as users start it: `mirrorscan --screenshot` (any image type), a bad --link,
and settings that persist (recent links: only those that connected)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from guisupport import non_background, qimage_array
from PySide6 import QtGui, QtWidgets

from app.settings import Settings
from app.window import DEFAULT_SIZE, MainWindow


def test_screenshot_option_writes_the_window_with_its_gl_view(tmp_path):
    out = tmp_path / "shot.png"
    env = dict(os.environ, HOME=str(tmp_path), XDG_CONFIG_HOME=str(tmp_path))  # own QSettings
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "app.main",
            "--speed",
            "8",
            "--screenshot",
            str(out),
            "--quit-after",
            "3",
        ],
        capture_output=True,
        text=True,
        timeout=90,
        env=env,
    )
    assert result.returncode == 0, result.stderr
    image = QtGui.QImage(str(out))
    assert (image.width(), image.height()) == DEFAULT_SIZE
    pixels = qimage_array(image)[..., :3]
    assert (pixels.max(axis=2) > 40).mean() > 0.5  # the window is not black
    # The 3D view (central, between the docks) is composited from its GL framebuffer:
    # a plain widget grab would leave it black.
    h, w = pixels.shape[:2]
    centre = image.copy(w // 3, h // 4, w // 3, h // 2)
    assert non_background(centre) > 500
    assert (qimage_array(centre)[..., :3].max(axis=2) < 8).mean() < 0.05


def test_layout_links_and_options_persist(qtbot, tmp_path):
    path = str(tmp_path / "terminal.ini")
    first = MainWindow(settings=Settings(path))
    qtbot.addWidget(first)
    first.resize(1100, 700)
    first.show()
    qtbot.waitExposed(first)
    first.docks["log"].hide()
    first.view3d.set_options({"color_by": "age", "decay_s": 7.0, "point_budget": 40_000})
    first.drive.speed_limit.setValue(310)
    first.settings.remember_link("serial:///dev/rfcomm0")
    first.close()

    second = MainWindow(settings=Settings(path))
    qtbot.addWidget(second)
    second.show()
    qtbot.waitExposed(second)
    try:
        assert second.size().width() == 1100 and second.size().height() == 700
        assert not second.docks["log"].isVisible()
        assert second.view3d.options()["color_by"] == "age"
        assert second.view3d.options()["decay_s"] == 7.0
        assert second.view3d.options()["point_budget"] == 40_000
        assert second.drive.speed_limit.value() == 310
        uris = [second.connection.uri.itemData(i) for i in range(second.connection.uri.count())]
        assert "serial:///dev/rfcomm0" in uris and "sim://demo" in uris
    finally:
        second.close()


def test_corrupt_settings_file_gives_defaults(qtbot, tmp_path):
    path = tmp_path / "terminal.ini"
    path.write_bytes(b"\x00\xff[window]\ngeometry=@ByteArray(garbage)\nstate=12\n[drive]\nspeed_limit=fast\n")
    w = MainWindow(settings=Settings(str(path)))
    qtbot.addWidget(w)
    try:
        assert w.drive.speed_limit.value() == 200
        assert np.all([d.isVisibleTo(w) for d in w.docks.values()])
    finally:
        w.close()


def test_widgets_import_neither_serial_nor_links():
    code = (
        "import sys, pkgutil, importlib, widgets\n"
        "for m in pkgutil.iter_modules(widgets.__path__): importlib.import_module('widgets.' + "
        "m.name)\n"
        "bad = sorted(n for n in sys.modules if n == 'serial' or n.startswith(('serial.', "
        "'backend.links')))\n"
        "print(len([n for n in sys.modules if n.startswith('widgets.')]), bad)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0, result.stderr
    count, bad = result.stdout.split(" ", 1)
    assert int(count) >= 7 and bad.strip() == "[]"


def test_bad_link_exits_2_before_the_window_opens(tmp_path):
    """Before: the window opened, the error sat in the event log, exit 0, and the URI was
    saved among the recent links."""
    env = dict(os.environ, HOME=str(tmp_path), XDG_CONFIG_HOME=str(tmp_path))
    for argv, what in ((["--link", "warp://nowhere"], "unknown link type 'warp'"),
                       (["--link", "sim:///no/such/scene.json"], "no such scene"),
                       (["--link", "tcp://127.0.0.1:1", "--seed", "3"], "--seed only applies")):
        result = subprocess.run([sys.executable, "-m", "app.main", *argv, "--quit-after", "2"],
                                capture_output=True, text=True, timeout=60, env=env)
        assert result.returncode == 2, (argv, result.stderr)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("mirrorscan: ") and what in lines[0], (
            result.stderr
        )
    assert not list(tmp_path.rglob("*.conf"))  # no window, no settings touched


def test_recent_links_keep_only_links_that_connected(qtbot, tmp_path):
    from guisupport import connect_sim

    w = MainWindow(settings=Settings(str(tmp_path / "terminal.ini")))
    qtbot.addWidget(w)
    w.show()
    try:
        w.connect_robot("warp://nowhere")
        w.connect_robot(f"serial://{tmp_path}/no-such-port")
        qtbot.waitUntil(
            lambda: sum("cannot connect" in line for line in w.log.lines()) == 2, timeout=10000
        )
        assert w.settings.recent_links() == []
        connect_sim(qtbot, w, "sim://demo")
        assert w.settings.recent_links() == ["sim://demo"]
    finally:
        w.close()
    assert Settings(str(tmp_path / "terminal.ini")).recent_links() == ["sim://demo"]


@pytest.mark.parametrize(
    "suffix,fmt,magic",
    [
        ("jpg", b"jpeg", b"\xff\xd8\xff"),
        ("jpeg", b"jpeg", b"\xff\xd8\xff"),
        ("png", b"png", b"\x89PNG"),
        ("bmp", b"bmp", b"BM"),
        ("webp", b"webp", b"RIFF"),
    ],
)
def test_screenshot_is_written_in_the_type_its_suffix_names(qtbot, tmp_path, suffix, fmt, magic):
    from app.screenshot import save_screenshot

    label = QtWidgets.QLabel("mirrorscan")
    qtbot.addWidget(label)
    label.resize(120, 40)
    label.show()
    qtbot.waitExposed(label)
    path = tmp_path / f"shot.{suffix}"
    assert save_screenshot(label, str(path)) == ""
    assert path.read_bytes().startswith(magic)
    reader = QtGui.QImageReader(str(path))
    reader.setDecideFormatFromContent(True)
    assert bytes(reader.format()) == fmt and reader.size().width() == 120
