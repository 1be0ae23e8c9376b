"""The paper's accuracy experiment on the virtual rig, before and after calibration.

Accuracy (the paper's definition, backend/sim/accuracy.py): 1 − |measured − true| / true,
true = a known target's distance from the LIDAR along x (walls at 1, 2, 3 m and a box 0.5 m in
front of each), measured = the mean x of the reconstructed points of one cell of the window
(mirror position α × 4° of β). The worst cell over the window and the distances is the figure
set next to the paper's 96 % (its worst, at the window's border) … 99.5 % (its best). The
absolute error per point (A1 noise included) is given as p50/p95 in mm. The rig has the
'typical' errors (backend/sim/rig_errors.py); "after" reconstructs with the rig calibrated
from two wall scans (backend/calibration.py). Not a speed figure: the numbers do not depend
on the machine. docs/accuracy.png draws the same maps (python -m bench.accuracy_figure).
"""
from __future__ import annotations

import numpy as np

from .measure import Context, NotAvailable


def run(ctx: Context) -> None:
    try:
        from backend.sim.accuracy import PAPER_ACCURACY, experiment
    except ImportError as exc:
        raise NotAvailable(f"accuracy experiment: {exc}") from None
    r = ctx.result
    seeds = ctx.pick((0,), (0, 1, 2))
    sweeps = ctx.pick(8, 12)
    rows, worst_before, worst_after = [], [], []
    for seed in seeds:
        result = experiment(seed, sweeps=sweeps)
        before, after, cal = result["before"], result["after"], result["calibration"]
        worst_before.append(before.worst)
        worst_after.append(after.worst)
        rows.append(
            {
                "seed": seed,
                "worst before (%)": before.worst * 100,
                "median before (%)": float(np.nanmedian(before.accuracy)) * 100,
                "worst after (%)": after.worst * 100,
                "p50 before (mm)": before.error_mm(50),
                "p95 before (mm)": before.error_mm(95),
                "p50 after (mm)": after.error_mm(50),
                "p95 after (mm)": after.error_mm(95),
                "calibration rms before→after (mm)": f"{cal.rms_before_mm:.1f} → "
                                                     f"{cal.rms_after_mm:.1f}",
            }
        )
        ctx.log(f"seed {seed}: worst {before.worst:.4f} → {after.worst:.4f}")
    r.table("accuracy over the window (worst cell over walls at 1/2/3 m + box)", rows)
    r.exact("paper_worst", PAPER_ACCURACY[0], "")
    r.exact("paper_best", PAPER_ACCURACY[1], "")
    r.exact("worst_before", min(worst_before), "")
    r.exact("worst_after", min(worst_after), "")
    r.exact("abs_error_after_p95_mm", max(row["p95 after (mm)"] for row in rows), "mm")
    r.note(
        f"{sweeps} sweeps per distance, seeds {list(seeds)}; the paper: "
        f"{PAPER_ACCURACY[0] * 100:g}–"
        f"{PAPER_ACCURACY[1] * 100:g} %"
    )
    r.goal(
        "after calibration ≥ 99.5 % in every cell (the paper's best, everywhere)",
        min(worst_after),
        0.995,
        True,
    )
