"""Time until every vertical band of the window has been seen once: linear vs interlaced sweep.

This is physics, not CPU: the robot takes one slice per LIDAR rotation, so the time is
(rotations until covered) × rotation period.  Computed from the sweep order
(`backend.sim.sweep.sweep_sequence`, the firmware's definition), the A1's rotation period
and the settle rule of docs/protocol.md §4, then confirmed by running the virtual robot with
each order and timing its slices on the simulated clock.

Definition ("seen once"): the N mirror positions (default α 0…20° in 1° steps: N = 21) are
grouped into bands of ``BAND_STEPS`` = 4 consecutive positions (band of position i = i // 4:
{0–3}, {4–7}, …, {20}); the window is covered when every band has at least one slice, so a
coarse cover counts.  The clock starts when the first slice of a sweep begins and stops when
the rotation of the covering slice ends.  Any order needs at least one slice per band, so
⌈N / 4⌉ rotations is a lower bound for every order — the table shows how close each comes,
for other band widths too, and from a random moment (mean over all start phases) as well as
from a sweep start.

Settle rule: the next position is commanded when the rotation leaves the window; the next
window is used only if `settle_ms` have passed when it starts, else the robot waits a
rotation.  At 7.5 Hz with a 40° window that gap is 119 ms, far above the default 20 ms, so
every rotation yields a slice for both orders.
"""
from __future__ import annotations

import math

from .measure import Context, NotAvailable

BAND_STEPS = 4
ORDERS = {"linear": 0, "back-and-forth": 1, "interlaced": 2}


def rotations_per_slice(rotation_hz: float, window_deg: float, settle_ms: float) -> int:
    """Rotations each slice costs under the settle rule (1 unless settle exceeds the gap)."""
    period = 1.0 / rotation_hz
    gap = period * (1.0 - window_deg / 360.0)      # window end → next window start
    if settle_ms / 1000.0 <= gap:
        return 1
    return 1 + math.ceil((settle_ms / 1000.0 - gap) / period)


def slices_to_cover(sequence: list[int], n: int, band: int, start: int = 0) -> int:
    """Slices from `start` in the cyclic sequence until every band of `band` positions has one."""
    bands = -(-n // band)
    seen: set[int] = set()
    for k in range(4 * len(sequence)):
        seen.add(sequence[(start + k) % len(sequence)] // band)
        if len(seen) == bands:
            return k + 1
    raise ValueError("the sequence never covers the window")


def simulate(order: int, seconds: float, band: int):
    """The virtual robot with `order`: (rotations until covered from a sweep start, period s)."""
    from backend import protocol as p
    from backend.sim import VirtualRobot, load_scene

    robot = VirtualRobot(load_scene("demo"), seed=3)
    config = p.ScanConfig.DEFAULT
    n = (config.alpha_max_cdeg - config.alpha_min_cdeg) // config.alpha_step_cdeg + 1
    cfg = p.ScanConfig(
        **{**{f: getattr(config, f) for f in p.ScanConfig.FIELD_NAMES}, "order": order}
    )
    decoder = p.Decoder()
    robot.receive(p.encode(p.ConfigSet(9, cfg)))
    applied = False
    slices: list[tuple[float, int, bool]] = []
    for _ in range(int(seconds / 0.01)):
        for m in decoder.feed(robot.step(0.01)):
            if isinstance(m, p.ConfigApplied) and m.config_id == 9:
                applied = True
            elif isinstance(m, p.ScanSlice) and applied:
                slices.append((robot.time, m.step, bool(m.flags & p.SliceFlag.FIRST_OF_SWEEP)))
    starts = [k for k, s in enumerate(slices) if s[2]]
    if not starts:
        raise NotAvailable("the virtual robot sent no first-of-sweep slice")
    first = starts[0]
    seen: set[int] = set()
    for t, step, _ in slices[first:]:
        seen.add(step // band)
        if len(seen) == -(-n // band):
            times = [s[0] for s in slices[first:]]
            period = (times[-1] - times[0]) / (len(times) - 1)
            return (t - slices[first][0]) / period + 1, period
    raise NotAvailable(f"the virtual robot did not cover the window in {seconds:g} s")


def run(ctx: Context) -> None:
    try:
        from backend import protocol as p
        from backend.sim.scene import LidarSpec
        from backend.sim.sweep import position_count, sweep_sequence
    except ImportError as exc:
        raise NotAvailable(f"sweep definition: {exc}") from None
    r = ctx.result
    config = p.ScanConfig.DEFAULT
    n = position_count(config.alpha_min_cdeg, config.alpha_max_cdeg, config.alpha_step_cdeg)
    hz = LidarSpec().rotation_hz
    window = (config.beta_max_cdeg - config.beta_min_cdeg) / 100
    per_slice = rotations_per_slice(hz, window, config.settle_ms)
    period = 1.0 / hz
    r.note(
        f"N = {n} positions, A1 at {hz:g} Hz ({period * 1000:.1f} ms/rotation), {window:g}° "
        "window, "
        f"settle {config.settle_ms} ms → {per_slice} rotation(s) per slice"
    )

    sequences = {name: [i for i, _ in sweep_sequence(n, order)] for name, order in ORDERS.items()}
    rows = []
    for band in (1, 2, 4, 8):
        row = {
            "band (steps)": band,
            "bands": -(-n // band),
            "lower bound (s)": -(-n // band) * per_slice * period,
        }
        for name, seq in sequences.items():
            from_start = slices_to_cover(seq, n, band) * per_slice * period
            phases = [slices_to_cover(seq, n, band, s) for s in range(len(seq))]
            row[f"{name} from start (s)"] = from_start
            row[f"{name} mean (s)"] = sum(phases) / len(phases) * per_slice * period
        row["interlaced/linear"] = row["interlaced from start (s)"] / row["linear from start (s)"]
        rows.append(row)
    r.table("seconds until covered, by band width", rows)

    primary = next(row for row in rows if row["band (steps)"] == BAND_STEPS)
    linear = r.exact("linear_s", primary["linear from start (s)"], "s")
    interlaced = r.exact("interlaced_s", primary["interlaced from start (s)"], "s")
    r.exact("lower_bound_any_order_s", primary["lower bound (s)"], "s")
    r.exact("interlaced_over_linear", interlaced.median / linear.median, "")
    r.exact("interlaced_over_linear_mean_phase",
            primary["interlaced mean (s)"] / primary["linear mean (s)"], "")

    try:
        seconds = ctx.pick(5.0, 8.0)
        measured = {}
        for name in ("linear", "interlaced"):
            rotations, sim_period = simulate(ORDERS[name], seconds, BAND_STEPS)
            measured[name] = rotations * sim_period
            r.exact(f"virtual_robot_{name}_s", measured[name], "s")
        r.note(
            f"virtual robot (simulated clock): linear {measured['linear']:.2f} s, interlaced "
            f"{measured['interlaced']:.2f} s vs computed {linear.median:.2f} s / "
            f"{interlaced.median:.2f} s"
        )
    except ImportError as exc:
        r.note(f"virtual robot confirmation not available: {exc}")

    # The old goal, interlaced ≤ 1/4 of linear, is retired (issue 18): no order can cover 6 bands
    # in fewer than 6 slices, so 6/21 = 0.286 of linear is the floor at bands of 4 steps.  The
    # goal now is that floor itself.
    bound = primary["lower bound (s)"]
    r.goal(
        f"interlaced reaches the lower bound of any order (bands of {BAND_STEPS} steps, from a "
        "sweep "
        f"start; {bound / linear.median:.3f} of linear)",
        interlaced.median / bound,
        1.0,
        False,
        "of bound",
    )
    r.note(
        f"the lower bound of any order is {-(-n // BAND_STEPS)} slices for {-(-n // BAND_STEPS)} "
        "bands, "
        f"{bound / linear.median:.3f} of linear's {n}: the retired goal of ≤ 1/4 of linear was "
        "below it"
    )
