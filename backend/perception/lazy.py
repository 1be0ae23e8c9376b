"""Values computed on first use, for the parts of a result only some readers need.

:class:`_Deferred` (pure, may run twice under a race, one value kept), :class:`_Once` (side
effects: exactly once, others wait) and :class:`_LazyField` (a dataclass field that forces a
stored :class:`_Deferred` when read).
"""

from __future__ import annotations

import threading


class _Deferred:
    """A value computed on first use (then kept): what :class:`_LazyField` stores until then.

    Two threads forcing it at once may both compute it; the first stored wins and both get
    that one object (the computation is pure, so the values are the same anyway)."""

    __slots__ = ("_build", "_value")
    _UNSET = object()

    def __init__(self, build):
        self._build = build
        self._value = _Deferred._UNSET

    def value(self):
        value = self._value
        if value is _Deferred._UNSET:
            value = self._build()
            if self._value is _Deferred._UNSET:
                self._value = value
                self._build = None  # drop the inputs it kept alive
            value = self._value
        return value

    def __reduce__(self):  # pickled / deep-copied as the value itself
        return _forced, (self.value(),)


def _forced(value):
    return value


def _value_of(obstacles):
    """`_obstacles` returns () or a _Deferred of the Obstacle tuple."""
    return obstacles.value() if type(obstacles) is _Deferred else obstacles


class _Once:
    """A computation with side effects (the track update) that runs exactly once, by
    whichever thread asks first; others wait for it and get the same value."""

    __slots__ = ("_build", "_value", "_lock")

    def __init__(self, build):
        self._build = build
        self._value = _Deferred._UNSET
        self._lock = threading.Lock()

    def value(self):
        if self._value is _Deferred._UNSET:
            with self._lock:
                if self._value is _Deferred._UNSET:
                    self._value = self._build()
                    self._build = None
        return self._value


class _LazyField:
    """A dataclass field (no default) whose stored value may be a :class:`_Deferred`: reading
    the attribute forces it once and replaces it by the value, so readers only ever see the
    value (type, equality, repr, ``dataclasses.replace`` as before)."""

    def __set_name__(self, owner, name):
        self._name = name

    def __get__(self, obj, owner=None):
        if obj is None:
            raise AttributeError(self._name)  # dataclass: the field has no default
        value = obj.__dict__[self._name]
        if type(value) is _Deferred:
            value = value.value()
            obj.__dict__[self._name] = value
        return value

    def __set__(self, obj, value):  # only via the dataclass __init__ (object.__setattr__)
        obj.__dict__[self._name] = value
