"""Running GUI measurements: under the user's X display if there is one, else under Xvfb."""
from __future__ import annotations

import os
import shutil

from .measure import NotAvailable

XVFB_SCREEN = "-screen 0 1280x900x24"


def terminal_display(*modules: str) -> str:
    """The display a terminal bench runs on (see gui_command); NotAvailable when the terminal
    (or one of ``modules``) cannot be imported, or there is no display to be had."""
    import importlib

    for name in ("app.window", *modules):
        try:
            importlib.import_module(name)
        except ImportError as exc:
            raise NotAvailable(f"the terminal: {exc}") from None
    return gui_command([])[1]


def gui_command(argv: list[str]) -> tuple[list[str], str]:
    """(argv to run a Qt program with a real X server, a description of that server).

    Uses $DISPLAY when set; otherwise wraps the command in `xvfb-run -a` (software GL,
    Mesa llvmpipe).  NotAvailable when neither is possible.
    """
    if os.environ.get("DISPLAY"):
        return list(argv), f"DISPLAY={os.environ['DISPLAY']}"
    xvfb = shutil.which("xvfb-run")
    if xvfb is None:
        raise NotAvailable("no DISPLAY and no xvfb-run (apt install xvfb xauth)")
    return [xvfb, "-a", "-s", XVFB_SCREEN, *argv], "Xvfb (xvfb-run -a), Mesa software GL"


def gui_env() -> dict:
    """The environment for a GUI child: Qt on xcb (a GL context needs a real X server)."""
    env = dict(os.environ)
    env.pop("QT_QPA_PLATFORM", None)
    env["QT_QPA_PLATFORM"] = "xcb"
    return env
