"""Optional gamepad driving: a standard SDL game controller read through pygame.

pygame is an optional extra (``pip install mirrorscan[gamepad]``).  Without it, or without an
SDL joystick subsystem, :class:`GamepadPoller` says so once ("no gamepad support …") and
does nothing else; the terminal works as before.

Three parts, each testable on its own:

* :func:`stick_to_setpoint` — pure arithmetic: left stick → ``(speed_mm_s, turn_mrad_s)``;
* :class:`PygameReader` — the only code that touches pygame: pumps SDL's events (hot-plug),
  keeps the first game controller open and reads its state as a :class:`GamepadState`;
* :class:`GamepadPoller` — a 25 Hz QTimer on the GUI thread that turns states into intents
  (setpoints, e-stop, manual override, reset) as Qt signals; 4 Hz while no pad is present,
  so a pad plugged in is found within 0.25 s.  It talks to no robot: the window
  connects the signals to the drive panel, like the keys.

Mapping of a standard SDL game controller (SDL names buttons by position, so a PlayStation
pad's ○ is "B" and ✕ is "A"):

=================  ============================================================
left stick         drive: forward/back = speed, left/right = turn
B (east button)    **e-stop** (all robots; always wins over everything else)
A (south button)   toggle manual override (like the M key)
Start              reset the e-stop (→ IDLE, never straight back into motion)
X, Y, the rest     unused
=================  ============================================================
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from PySide6 import QtCore

POLL_HZ = 25  # QGroundControl's joystick rate while moving (docs/terminal.md, gamepad)
SEARCH_HZ = 4  # with no pad: look for one plugged in this often (an idle terminal's CPU)
DEADZONE = 0.15  # stick deflection (0…1) that counts as "not touched": pads drift by ≈ 0.05–0.1
NO_SUPPORT = "no gamepad support (pip install mirrorscan[gamepad])"

ESTOP_BUTTON = "b"
MANUAL_BUTTON = "a"
RESET_BUTTON = "start"


def stick_to_setpoint(x: float, y: float, deadzone: float, speed_limit_mm_s: int,
                      max_turn_mrad_s: int) -> tuple[int, int] | None:
    """A stick position → ``(speed_mm_s, turn_mrad_s)``, or None inside the dead zone.

    ``x`` and ``y`` are in SDL's convention, −1…1: x grows to the right, y grows *down*
    (towards the player).  So stick forward (y < 0) gives +speed and stick left (x < 0) gives
    +turn, counter-clockwise like the robot frame's yaw.

    The dead zone is radial (a circle of radius ``deadzone``): inside it the stick is idle and
    the answer is None, so a resting, slightly drifting stick never takes over.  Outside it
    the response is *linear* in the deflection, rescaled so it starts from 0 at the dead
    zone's edge (no jump) and reaches the limits at full deflection: half-way between the
    edge and full stick is half the speed limit.  Linear rather than expo because the speed
    limit slider already gives fine control; out-of-range or non-finite input is clamped or
    treated as idle, and the result is always within ±limit, ±max turn.
    """
    if not (math.isfinite(x) and math.isfinite(y)):
        return None
    deadzone = min(max(deadzone, 0.0), 0.95)  # a dead zone of the whole range would divide by 0
    x = min(1.0, max(-1.0, x))
    y = min(1.0, max(-1.0, y))
    deflection = math.hypot(x, y)
    if deflection <= deadzone:
        return None
    # Scale the vector so its length runs 0 → 1 from the dead zone's edge to full deflection
    # (a diagonal has length √2; cap at 1 so corners do not exceed the limits).
    gain = min(1.0, (deflection - deadzone) / (1.0 - deadzone)) / deflection
    speed = -y * gain * speed_limit_mm_s
    turn = -x * gain * max_turn_mrad_s
    speed = max(-speed_limit_mm_s, min(speed_limit_mm_s, round(speed)))
    turn = max(-max_turn_mrad_s, min(max_turn_mrad_s, round(turn)))
    return int(speed), int(turn)


@dataclass(frozen=True)
class GamepadState:
    """What one poll of a controller says: its name, the left stick, the buttons held."""

    name: str
    x: float = 0.0  # left stick, SDL convention (see stick_to_setpoint)
    y: float = 0.0
    # "a", "b", "x", "y", "start", "back"
    buttons: frozenset[str] = field(default_factory=frozenset)


class GamepadReader(Protocol):
    """The read interface the poller needs (the real one is :class:`PygameReader`)."""

    def read(self) -> GamepadState | None:
        """The first controller's state, or None when none is plugged in."""

    def close(self) -> None: ...


class GamepadUnavailable(Exception):
    """No gamepad support here (pygame missing, no SDL joystick subsystem); one line."""


@contextlib.contextmanager
def _environment(**values: str):
    """Set environment variables for the duration of SDL's initialisation only."""
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class PygameReader:
    """The first SDL game controller, read through pygame (SDL2's game-controller layer).

    pygame's event pump (which also does SDL's hot-plug detection) needs its video subsystem,
    so that is initialised with SDL's *dummy* driver: no window, no connection to the display.
    SDL's signal handlers are turned off (it would take SIGTERM) so signals stay the terminal's.
    A joystick SDL has no game-controller mapping for is named but not used (its axes mean nothing
    known).
    """

    _AXIS_MAX = 32767.0

    def __init__(self):
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        try:
            import pygame
            from pygame._sdl2 import controller
        except ImportError:
            raise GamepadUnavailable(NO_SUPPORT) from None
        try:
            with _environment(SDL_VIDEODRIVER="dummy", SDL_NO_SIGNAL_HANDLERS="1",
                              SDL_JOYSTICK_ALLOW_BACKGROUND_EVENTS="1"):
                pygame.display.init()
                pygame.joystick.init()
                controller.init()
        except pygame.error as exc:
            raise GamepadUnavailable(f"no gamepad support (SDL: {exc})") from None
        self._pygame = pygame
        self._controller = controller
        self._hotplug = {pygame.CONTROLLERDEVICEADDED, pygame.CONTROLLERDEVICEREMOVED,
                         pygame.JOYDEVICEADDED, pygame.JOYDEVICEREMOVED}
        self._buttons = {
            "a": pygame.CONTROLLER_BUTTON_A,
            "b": pygame.CONTROLLER_BUTTON_B,
            "x": pygame.CONTROLLER_BUTTON_X,
            "y": pygame.CONTROLLER_BUTTON_Y,
            "start": pygame.CONTROLLER_BUTTON_START,
            "back": pygame.CONTROLLER_BUTTON_BACK,
        }
        self._pad = None  # the open pygame._sdl2.controller.Controller
        self._unmapped = ""  # name of a joystick without a controller mapping
        self._scan()

    def _scan(self) -> None:
        """Open the first game controller (after a hot-plug event or a vanished pad)."""
        if self._pad is not None:
            with contextlib.suppress(self._pygame.error):
                self._pad.quit()
        self._pad, self._unmapped = None, ""
        count = self._pygame.joystick.get_count()
        for index in range(count):
            if self._controller.is_controller(index):
                self._pad = self._controller.Controller(index)
                return
        if count:
            self._unmapped = self._pygame.joystick.Joystick(0).get_name()

    def read(self) -> GamepadState | None:
        changed = any(e.type in self._hotplug for e in self._pygame.event.get())
        if changed or (self._pad is not None and not self._pad.attached()):
            self._scan()
        pad = self._pad
        if pad is None:
            return (
                GamepadState(f"{self._unmapped} (not a known game controller)")
                if self._unmapped
                else None
            )
        axis = self._pygame
        x = pad.get_axis(axis.CONTROLLER_AXIS_LEFTX) / self._AXIS_MAX
        y = pad.get_axis(axis.CONTROLLER_AXIS_LEFTY) / self._AXIS_MAX
        held = frozenset(name for name, button in self._buttons.items() if pad.get_button(button))
        return GamepadState(pad.name, x, y, held)

    def close(self) -> None:
        with contextlib.suppress(self._pygame.error):
            if self._pad is not None:
                self._pad.quit()
            self._controller.quit()
            self._pygame.joystick.quit()
            self._pygame.display.quit()
        self._pad = None


def open_reader() -> GamepadReader:
    """The real reader; raises :class:`GamepadUnavailable` with a one-line reason."""
    return PygameReader()


class GamepadPoller(QtCore.QObject):
    """Polls a :class:`GamepadReader` at :data:`POLL_HZ` on the GUI thread; emits intents.

    * :attr:`setpoint` every poll while the stick is out of the dead zone, and one final
      ``(0, 0)`` when it returns (or the pad goes away, or the e-stop button is held);
    * :attr:`estop_requested` on the e-stop button's press edge — it wins: while it is held
      the stick and the other buttons are ignored;
    * :attr:`manual_toggle_requested` / :attr:`estop_reset_requested` on their press edges;
    * :attr:`device_changed` with the label text: the controller's name, "none", or why there
      is no gamepad support (reported once; the poller then does nothing).

    ``limits`` returns ``(speed_limit_mm_s, max_turn_mrad_s)`` at each poll, so the drive
    panel's speed limit applies to the stick too.
    """

    setpoint = QtCore.Signal(int, int)  # speed_mm_s, turn_mrad_s
    estop_requested = QtCore.Signal()
    manual_toggle_requested = QtCore.Signal()
    estop_reset_requested = QtCore.Signal()
    device_changed = QtCore.Signal(str)

    def __init__(self, limits: Callable[[], tuple[int, int]],
                 reader_factory: Callable[[], GamepadReader] = open_reader,
                 deadzone: float = DEADZONE, parent=None):
        super().__init__(parent)
        self._limits = limits
        self._factory = reader_factory
        self.deadzone = deadzone
        self.reader: GamepadReader | None = None
        self.device = ""  # the last text sent with device_changed
        self._buttons: frozenset[str] = frozenset()
        self._driving = False  # a non-idle setpoint was sent and no final zero yet
        self._stopped = False
        self._timer = QtCore.QTimer(self)
        self._timer.setInterval(1000 // POLL_HZ)
        self._timer.timeout.connect(self.poll)

    def start(self) -> None:
        """Open the reader and poll; does nothing once :meth:`stop` was called."""
        if self.reader is not None or self._stopped:
            return
        try:
            self.reader = self._factory()
        except GamepadUnavailable as exc:
            self._report(str(exc))
            return
        self.poll()
        self._timer.start()

    def stop(self) -> None:
        """Stop for good and close the reader (a start still scheduled then does nothing)."""
        self._stopped = True
        self._timer.stop()
        reader, self.reader = self.reader, None
        if reader is not None:
            with contextlib.suppress(Exception):
                reader.close()

    def poll(self) -> None:
        """One poll: read the pad, emit what changed.  A failing reader stops the poller."""
        if self.reader is None:
            return
        try:
            state = self.reader.read()
        except Exception as exc:  # a driver error must not become a traceback every 40 ms
            self._release()
            self.stop()
            self._report(f"gamepad stopped: {type(exc).__name__}: {exc}")
            return
        self._report(state.name if state is not None else "none")
        interval = 1000 // (POLL_HZ if state is not None else SEARCH_HZ)
        if self._timer.interval() != interval:
            self._timer.setInterval(interval)
        held = state.buttons if state is not None else frozenset()
        pressed, self._buttons = held - self._buttons, held
        if ESTOP_BUTTON in held:
            self._release()
            if ESTOP_BUTTON in pressed:
                self.estop_requested.emit()
            return
        if RESET_BUTTON in pressed:
            self.estop_reset_requested.emit()
        if MANUAL_BUTTON in pressed:
            self.manual_toggle_requested.emit()
        target = None
        if state is not None:
            target = stick_to_setpoint(state.x, state.y, self.deadzone, *self._limits())
        if target is None:
            self._release()
        else:
            self._driving = True
            self.setpoint.emit(*target)

    def _release(self) -> None:
        if self._driving:
            self._driving = False
            self.setpoint.emit(0, 0)

    def _report(self, text: str) -> None:
        if text != self.device:
            self.device = text
            self.device_changed.emit(text)
