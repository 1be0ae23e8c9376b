"""Can a window open here? Asked before Qt is started, because Qt does not raise when it finds
no usable display: it prints advice (often about reinstalling xcb-cursor0) and aborts the
process (exit 134). This module answers with one line instead, without importing Qt.

X11 is probed with libxcb's own ``xcb_connect`` (the library Qt's xcb plugin uses), through
ctypes: it reads the same DISPLAY and XAUTHORITY as Qt, so a stale ``DISPLAY=:99`` (no server),
a server that refuses us (authorisation) or a bad display name are all caught, and it returns
an error code instead of aborting. Wayland is probed by connecting to its socket.
"""

from __future__ import annotations

import ctypes
import os
import socket
import sys
from collections.abc import Mapping

# Platforms Qt opens on a display server; any other QT_QPA_PLATFORM (offscreen, vnc, eglfs …)
# needs none, so it is not second-guessed here.
_X11 = ("xcb",)
_WAYLAND = ("wayland", "wayland-egl")

# xcb_connection_has_error codes (xcb.h)
_XCB_ERRORS = {
    1: "no X server answers there, or it refused the connection",
    5: "not a valid display name",
    6: "the display has no such screen",
}


def display_problem(environ: Mapping[str, str] | None = None) -> str | None:
    """Why no window can open with this environment, or None (also None off Linux/BSD, where
    the platform always has a display)."""
    env = os.environ if environ is None else environ
    if sys.platform in ("win32", "darwin"):
        return None
    asked = [
        name.split(":", 1)[0].strip()
        for name in env.get("QT_QPA_PLATFORM", "").split(";")
        if name.strip()
    ]
    if asked and not any(name in _X11 + _WAYLAND for name in asked):
        return None
    x_wanted = not asked or any(name in _X11 for name in asked)
    wayland_wanted = not asked or any(name in _WAYLAND for name in asked)
    display, wayland = env.get("DISPLAY", ""), env.get("WAYLAND_DISPLAY", "")
    if not display and not (wayland and wayland_wanted):
        return "no display (DISPLAY is not set)"
    problems = []
    if x_wanted and display:
        problem = x_display_problem(display)
        if problem is None:
            return None
        problems.append(problem)
    if wayland_wanted and wayland:
        problem = wayland_problem(wayland, env.get("XDG_RUNTIME_DIR", ""))
        if problem is None:
            return None
        problems.append(problem)
    missing = "WAYLAND_DISPLAY" if wayland_wanted else "DISPLAY"
    return (
        "; ".join(problems)
        or f"QT_QPA_PLATFORM={env.get('QT_QPA_PLATFORM')} but {missing} is not set"
    )


def x_display_problem(display: str) -> str | None:
    """Connect to the X display `display` and hang up; the reason it failed, or None."""
    try:
        xcb = ctypes.CDLL("libxcb.so.1")
    except OSError:
        return None  # cannot probe; Qt's xcb plugin will report the missing library itself
    xcb.xcb_connect.restype = ctypes.c_void_p
    xcb.xcb_connect.argtypes = [ctypes.c_char_p, ctypes.POINTER(ctypes.c_int)]
    xcb.xcb_connection_has_error.argtypes = [ctypes.c_void_p]
    xcb.xcb_disconnect.argtypes = [ctypes.c_void_p]
    screen = ctypes.c_int(0)
    connection = xcb.xcb_connect(display.encode(), ctypes.byref(screen))
    try:
        error = xcb.xcb_connection_has_error(connection) if connection else 1
    finally:
        if connection:
            xcb.xcb_disconnect(connection)  # also frees the error object xcb returns on failure
    if not error:
        return None
    return f"cannot open the X display {display!r}: {_XCB_ERRORS.get(error, f'xcb error {error}')}"


def wayland_problem(name: str, runtime_dir: str) -> str | None:
    """Connect to the Wayland compositor's socket and hang up; the reason it failed, or None."""
    path = name if os.path.isabs(name) else os.path.join(runtime_dir, name)
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.settimeout(2.0)
            s.connect(path)
    except OSError as exc:
        return f"cannot reach the Wayland display {name!r} ({exc.strerror or exc})"
    return None
