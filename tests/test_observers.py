"""backend.observers.Caller: the one observer type (session events, arbiter events, perception)."""

from __future__ import annotations

from backend.control import Arbiter
from backend.observers import Caller


def test_callbacks_are_called_in_order_with_the_arguments_until_removed():
    calls: list = []
    caller: Caller = Caller()
    first = caller.add(lambda *a, **k: calls.append(("first", a, k)))
    caller.add(lambda *a, **k: calls.append(("second", a, k)))
    caller.call(1, "x", key=2)
    assert calls == [("first", (1, "x"), {"key": 2}), ("second", (1, "x"), {"key": 2})]
    first()  # the returned remover
    first()  # twice is harmless
    calls.clear()
    caller.call(3)
    assert calls == [("second", (3,), {})] and len(caller) == 1


def test_a_failing_callback_is_counted_and_the_others_still_run():
    got: list = []
    caller: Caller = Caller()
    caller.add(lambda v: 1 / 0)
    caller.add(got.append)
    caller.call(5)
    caller.call(6)
    assert got == [5, 6] and caller.failures == 2


def test_a_callback_may_remove_itself_while_being_called():
    got: list = []
    caller: Caller = Caller()

    def once(v):
        got.append(v)
        caller.remove(once)

    caller.add(once)
    caller.add(lambda v: got.append(-v))
    caller.call(1)
    caller.call(2)
    assert got == [1, -1, -2]


def test_the_arbiter_tells_its_listeners_through_a_caller():
    events: list = []
    arbiter = Arbiter(listener=lambda *e: events.append(("ctor", e[1])))
    remove = arbiter.subscribe(lambda *e: events.append(("late", e[1])))
    arbiter.take_manual(0.0)
    kinds = {who for who, kind in events if kind == "mode"}
    assert kinds == {"ctor", "late"}
    remove()
    events.clear()
    arbiter.stop(1.0)
    assert events and all(who == "ctor" for who, _ in events)


def test_perception_tells_its_subscribers_through_a_caller():
    import numpy as np

    from backend.perception import Perception

    perception = Perception()
    got: list = []
    perception.subscribe(lambda result: 1 / 0)  # a faulty listener does not stop the update
    remove = perception.subscribe(got.append)
    first = perception.update(np.zeros((0, 3), np.float32), (0.0, 0.0, 0.0), 1.0)
    assert got == [first] and perception.listeners.failures == 1
    remove()
    perception.update(np.zeros((0, 3), np.float32), (0.0, 0.0, 0.0), 2.0)
    assert got == [first] and len(perception.listeners) == 1

