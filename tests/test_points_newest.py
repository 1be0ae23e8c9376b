"""PointBuffer.newest / appended (a recorder's increment) against the full snapshot."""
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from backend.points import PointBuffer


@settings(max_examples=60, deadline=None)
@given(
    capacity=st.integers(1, 40),
    batches=st.lists(st.integers(0, 60), max_size=12),
    n=st.integers(0, 80),
    seed=st.integers(0, 2**16),
)
def test_newest_is_the_tail_of_the_snapshot(capacity, batches, n, seed):
    rng = np.random.default_rng(seed)
    buf = PointBuffer(capacity)
    t = 0.0
    for size in batches:
        buf.append(rng.normal(size=(size, 3)).astype(np.float32), t + np.arange(size), sweep=int(t))
        t += size
    # an oversize batch keeps its newest
    assert buf.appended == sum(min(b, capacity) for b in batches)
    whole = buf.snapshot()
    tail = buf.newest(n)
    keep = min(n, len(whole))
    np.testing.assert_array_equal(tail.xyz, whole.xyz[len(whole) - keep:])
    np.testing.assert_array_equal(tail.t, whole.t[len(whole) - keep:])
    np.testing.assert_array_equal(tail.sweep, whole.sweep[len(whole) - keep:])
    buf.clear()
    assert buf.appended == sum(min(b, capacity) for b in batches) and len(buf.newest(n)) == 0
