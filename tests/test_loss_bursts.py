"""LossBurstDetector (backend/loss_bursts.py) and the decoder's per-gap record it reads."""

from hypothesis import given, settings
from hypothesis import strategies as st

from backend import protocol as p
from backend.loss_bursts import LossBurstDetector


def _frames(seqs):
    return [p.encode(p.Heartbeat(i, 0), seq) for i, seq in enumerate(seqs)]


def test_the_decoder_lists_each_gap_of_the_last_feed():
    frames = _frames([0, 1, 4, 5, 6, 9, 250, 2])
    d = p.Decoder()
    d.feed(b"".join(frames[:3]))
    assert d.gaps == [2]
    d.feed(b"".join(frames[3:5]))
    assert d.gaps == []
    d.feed(b"".join(frames[5:]))
    assert d.gaps == [2, 240, 7]  # 9 → 250, and 250 → 2 across the wrap
    assert d.stats.lost_frames == sum([2, 2, 240, 7])


def test_noisy_bytes_leave_gaps_of_one_frame():
    """A flipped bit spoils its frame only: the decoder finds the next one (the premise)."""
    frames = _frames(range(40))
    stream = bytearray(b"".join(frames))
    for k in (3, 10, 17, 30):  # one bit in four frames far apart
        start = sum(map(len, frames[:k]))
        stream[start + k % len(frames[k])] ^= 0x08
    d = p.Decoder()
    d.feed(bytes(stream))
    assert d.gaps == [1, 1, 1, 1]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 0.05), st.integers(1, 5)), max_size=400))
def test_single_frame_gaps_never_warn_however_many(steps):
    det = LossBurstDetector()
    t = 0.0
    for dt, n in steps:
        t += dt
        assert det.feed([1] * n, t) is None
    assert det.bursts == 0


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(2, 200), min_size=1, max_size=30), st.floats(1.01, 10.0))
def test_bursts_further_apart_than_the_window_allows_never_warn(sizes, spacing):
    det = LossBurstDetector(window_s=2.0, min_bursts=3)
    for i, gap in enumerate(sizes):  # at most 2 of them within any 2 s
        assert det.feed([gap], i * spacing) is None
    assert det.bursts == len(sizes)


def test_three_bursts_in_the_window_warn_once_then_after_the_repeat_time():
    det = LossBurstDetector(window_s=2.0, min_bursts=3, repeat_s=30.0)
    assert det.feed([4], 10.0) is None
    assert det.feed([1], 10.2) is None  # a single on the side: still mostly bursts
    assert det.feed([3], 10.5) is None
    warning = det.feed([5], 11.0)
    assert warning is not None and (warning.missing, warning.bursts) == (12, 3)
    assert warning.span_s == 1.0
    assert warning.text("/dev/ttyUSB0") == ("frames are vanishing in bursts (12 missing in 1.0 s): "
                                            "another program may be reading /dev/ttyUSB0")
    again = []
    for k in range(1, 70):  # the thief goes on: the next warning 30 s after the first
        t = 11.0 + k * 0.5
        if det.feed([3], t) is not None:
            again.append(t)
    assert again == [41.0] and det.warnings == 2 and det.bursts == 3 + 69


def test_bursts_drowned_in_single_losses_are_noise_not_a_reader():
    det = LossBurstDetector(window_s=2.0, min_bursts=3, min_share=0.25)
    t = 0.0
    for k in range(200):  # a very noisy line: 100 losses a second, one in 20 two frames wide
        t += 0.01
        assert det.feed([2 if k % 20 == 0 else 1], t) is None
    assert det.bursts == 10


def test_several_gaps_in_one_feed_count_one_by_one():
    det = LossBurstDetector(min_bursts=3)
    assert det.feed([], 1.0) is None
    warning = det.feed([2, 6, 3], 1.0)
    assert warning is not None and warning.missing == 11 and warning.span_s == 0.0
