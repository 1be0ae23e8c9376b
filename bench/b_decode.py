"""Wire decode throughput: `protocol.Decoder.feed` on a captured stream, clean and 1 % corrupt.

The stream is the virtual robot's uplink in the demo scene (default config), or the same
message mix built from encoded frames when the simulator is missing.  It is fed in
4096-byte reads, as a serial link delivers it, to a fresh decoder per repeat.

The corrupt stream has 1 % of its bytes replaced by other values at random positions: with
frames of 50–260 bytes most frames are hit, so this is a resync stress test.  Besides the
speed it checks that the decoder recovers *every* frame no corrupted byte touched
(``recovered_intact_frames`` should be 100 %) and yields no made-up frame.

Baseline for the speed: one robot's link, 115 200 baud = 11 520 B/s — the ratio is how many
robots' worth of bytes one core decodes (before reconstruction and perception).
"""
from __future__ import annotations

from .measure import Context, NotAvailable, repeat
from .streams import capture, corrupt, frame_spans

READ_SIZE = 4096
LINK_BYTES_PER_S = 11_520


def feed_all(make_decoder, stream: bytes) -> list:
    """Every message of `stream`, fed in READ_SIZE reads to `make_decoder()`."""
    decoder = make_decoder()
    out = []
    for i in range(0, len(stream), READ_SIZE):
        out += decoder.feed(stream[i:i + READ_SIZE])
    return out


def run(ctx: Context) -> None:
    try:
        from backend import protocol as p
    except ImportError as exc:
        raise NotAvailable(f"backend.protocol: {exc}") from None
    r = ctx.result
    stream, source = capture(ctx.pick(20.0, 60.0))
    repeats = ctx.pick(5, 9)
    messages = feed_all(p.Decoder, stream)
    samples = sum(m.n_samples for m in messages if isinstance(m, (p.ScanSlice, p.PlanarScan)))
    r.note(f"stream: {source}: {len(stream)} bytes, {len(messages)} frames, {samples} samples")

    clean_s = repeat(lambda: feed_all(p.Decoder, stream), repeats)
    r.metric("clean_MB_per_s", [len(stream) / s / 1e6 for s in clean_s], "MB/s")
    r.metric("clean_samples_per_s", [samples / s for s in clean_s], "samples/s")
    r.metric("clean_frames_per_s", [len(messages) / s for s in clean_s], "frames/s")
    links = r.metric(
        "clean_vs_one_link", [len(stream) / s / LINK_BYTES_PER_S for s in clean_s], "× 11.52 kB/s"
    )

    bad, positions = corrupt(stream, 0.01, seed=7)
    spans = frame_spans(stream)
    hit = set()
    j = 0
    for k, (start, end) in enumerate(spans):  # positions are sorted: one merge pass
        while j < len(positions) and positions[j] < start:
            j += 1
        if j < len(positions) and positions[j] < end:
            hit.add(k)
    intact = [m for k, m in enumerate(messages) if k not in hit]
    decoder = p.Decoder()
    got = feed_all(lambda: decoder, bad)
    got_set, sent_set = set(got), set(messages)
    recovered = sum(1 for m in intact if m in got_set)
    made_up = sum(1 for m in got if m not in sent_set)
    bad_s = repeat(lambda: feed_all(p.Decoder, bad), repeats)
    r.metric("corrupt_MB_per_s", [len(bad) / s / 1e6 for s in bad_s], "MB/s")
    r.metric(
        "corrupt_samples_per_s (recovered)",
        [
            sum(m.n_samples for m in got if isinstance(m, (p.ScanSlice, p.PlanarScan))) / s
            for s in bad_s
        ],
        "samples/s",
    )
    r.metric("corrupt_vs_clean_speed", [c / b for c, b in zip(clean_s, bad_s, strict=False)], "×")
    r.exact("frames_hit_by_corruption", len(hit) / len(spans) * 100, "%")
    share = r.exact("recovered_intact_frames", recovered / max(1, len(intact)) * 100, "%")
    r.exact("made_up_frames", made_up, "frames")
    st = decoder.stats
    r.note(
        f"corrupt stream: {positions.size} bytes changed; decoder counted {st.bad_frames} bad "
        "frames, "
        f"{st.discarded_bytes} discarded bytes, {st.lost_frames} lost by seq"
    )

    r.goal("decodes ≥ 100 robots' links on one core", links.median, 100, True, "×")
    r.goal("recovers every intact frame of the 1 % corrupt stream", share.median, 100, True, "%")
    r.goal("no made-up frames", made_up, 0, False, "frames")
