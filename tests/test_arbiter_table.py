"""The arbiter's transition table, row by row, through the arbiter's public requests.

EXPECTED is written out here independently of backend.control's tables: for every mode and
every trigger, the mode that must follow ("refused": the request is refused with a reason and
the mode stays).  Triggers that only the command loop raises (a command gap, the goal, stuck)
are driven through commands where the mode can raise them, and fired directly elsewhere.
"""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from backend.control import REFUSED, TRANSITIONS, Arbiter, Mode, Trigger
from backend.perception import Perception

I, A, M, S, E = Mode.IDLE, Mode.AUTO, Mode.MANUAL, Mode.STUCK, Mode.ESTOP  # noqa: E741  (table)
R = "refused"
T = Trigger
#            from:   IDLE  AUTO  MANUAL STUCK ESTOP
EXPECTED = {
    T.TAKE_MANUAL:   (M,    M,    M,     M,    R),
    T.ENGAGE_AUTO:   (A,    A,    A,     A,    R),
    T.STOP:          (I,    I,    I,     I,    R),
    T.ESTOP:         (E,    E,    E,     E,    E),
    T.RESET_ESTOP:   (I,    A,    M,     S,    I),
    T.LINK_LOST:     (I,    I,    I,     S,    E),
    T.ROBOT_STOPPED: (I,    I,    I,     S,    E),
    T.COMMAND_GAP:   (I,    I,    I,     S,    E),
    T.GOAL_REACHED:  (I,    I,    M,     S,    E),
    T.STUCK:         (I,    S,    M,     S,    E),
}
FROM = (I, A, M, S, E)


def test_the_table_covers_every_mode_and_trigger():
    assert set(EXPECTED) == set(Trigger)
    for trigger, outcomes in EXPECTED.items():
        for mode, want in zip(FROM, outcomes, strict=False):
            got = (
                "refused" if (mode, trigger) in REFUSED else TRANSITIONS.get((mode, trigger), mode)
            )
            assert got == want, f"{mode.value} + {trigger.value}"


def free_space(t, pose=(0.0, 0.0, 0.0)):
    behind = np.array([[pose[0] - 3.0, pose[1] + y, 0.15] for y in (-0.5, 0.0, 0.5)], np.float32)
    return Perception().update(behind, pose, now=t)


def enter(arbiter: Arbiter, mode: Mode, t: float) -> None:
    """Bring a fresh arbiter into `mode` the way it happens in use."""
    if mode is M:
        arbiter.take_manual(t)
    elif mode is A:
        arbiter.engage_auto(t)
    elif mode is E:
        arbiter.estop(t, "test")
    elif mode is S:
        arbiter.set_auto(stall_window_s=0.5)
        arbiter.engage_auto(t)
        for k in range(1, 40):  # commanded forward, the (synthetic) robot never moves: stalled
            arbiter.command(t + 0.05 * k, free_space(t + 0.05 * k))
    assert arbiter.mode is mode


def fire(arbiter: Arbiter, mode: Mode, trigger: Trigger, t: float) -> bool:
    """Raise `trigger` the public way; False where the request was refused."""
    requests = {
        T.TAKE_MANUAL: arbiter.take_manual,
        T.ENGAGE_AUTO: arbiter.engage_auto,
        T.STOP: arbiter.stop,
        T.RESET_ESTOP: arbiter.reset_estop,
        T.LINK_LOST: arbiter.link_lost,
    }
    if trigger in requests:
        return requests[trigger](t) is not False or trigger is T.RESET_ESTOP
    if trigger is T.ESTOP:
        arbiter.estop(t, "test")
    elif trigger is T.ROBOT_STOPPED:
        arbiter.robot_stopped(t, "robot's DRIVE watchdog")
    elif trigger is T.COMMAND_GAP:
        arbiter.command(t)
        arbiter.command(t + 0.8)   # longer than the robot's 500 ms watchdog
    elif trigger is T.GOAL_REACHED and mode is A:
        arbiter.set_auto(goal_xy=(0.1, 0.0))
        arbiter.engage_auto(t)
        arbiter.command(t, free_space(t))
    elif trigger is T.STUCK and mode is A:
        arbiter.set_auto(stall_window_s=0.5)
        arbiter.engage_auto(t)
        for k in range(1, 40):
            arbiter.command(t + 0.05 * k, free_space(t + 0.05 * k))
    else:   # the command loop raises these only in AUTO: fire them as it would
        with arbiter._lock:
            arbiter._fire(t, trigger, "test")
    return True


@pytest.mark.parametrize("mode,trigger", list(itertools.product(FROM, Trigger)),
                         ids=lambda v: v.value.replace(" ", "-"))
def test_every_row(mode, trigger):
    events = []
    arbiter = Arbiter(listener=lambda *e: events.append(e))
    enter(arbiter, mode, 1.0)
    before = len(events)
    want = EXPECTED[trigger][FROM.index(mode)]
    ok = fire(arbiter, mode, trigger, 10.0)
    if want == "refused":
        assert not ok and arbiter.mode is mode
        assert any(kind == "control" and "refused" in text for _, kind, text, _ in events[before:])
    else:
        assert arbiter.mode is want
        changes = [d for _, kind, _, d in events[before:] if kind == "mode"]
        if want is not mode:   # every transition is an event with its reason
            assert changes and changes[-1]["to"] == want.value and changes[-1]["reason"]
        elif trigger not in (T.STUCK, T.GOAL_REACHED):
            assert not changes
