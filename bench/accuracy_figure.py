"""Draw the accuracy experiment as a heat map PNG (docs/accuracy.png).

    python -m bench.accuracy_figure docs/accuracy.png [--seed 0] [--sweeps 12]

Two panels, before and after calibration: accuracy (backend/sim/accuracy.py's definition)
per mirror position α (rows) × β bin (columns), worst over walls at 1, 2 and 3 m with a box
0.5 m in front of each; the paper's 96–99.5 % marked on the colour bar. Qt draws it offscreen
(no display needed); the colours are pyqtgraph's viridis map.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

LOW, HIGH = 0.95, 1.0   # the colour scale's range
CELL_W, CELL_H = 40, 15
MARGIN_L, MARGIN_T = 70, 84
PANEL_GAP = 90


def _colours(values: np.ndarray) -> np.ndarray:
    import pyqtgraph as pg

    cmap = pg.colormap.get("viridis")
    scaled = np.clip((values - LOW) / (HIGH - LOW), 0.0, 1.0)
    return cmap.map(np.nan_to_num(scaled), mode="byte")


def draw(before, after, path: str, title: str) -> None:
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    from PySide6.QtCore import QRectF, Qt
    from PySide6.QtGui import QColor, QFont, QGuiApplication, QImage, QPainter, QPen

    app = QGuiApplication.instance() or QGuiApplication(sys.argv[:1])
    n_alpha, n_beta = before.accuracy.shape
    panel_w, panel_h = n_beta * CELL_W, n_alpha * CELL_H
    width = MARGIN_L + 2 * panel_w + PANEL_GAP + 220
    height = MARGIN_T + panel_h + 90
    image = QImage(width, height, QImage.Format.Format_RGB32)
    image.fill(QColor("white"))
    p = QPainter(image)
    p.setRenderHint(QPainter.RenderHint.Antialiasing)
    font = QFont()
    font.setPixelSize(12)
    p.setFont(font)
    p.setPen(QColor("black"))
    p.drawText(QRectF(0, 6, width, 20), Qt.AlignmentFlag.AlignHCenter, title)

    for k, (label, amap) in enumerate((("before calibration (nominal rig)", before),
                                       ("after calibration", after))):
        x0 = MARGIN_L + k * (panel_w + PANEL_GAP)
        y0 = MARGIN_T
        colours = _colours(amap.accuracy.ravel()).reshape(n_alpha, n_beta, 4)
        for i in range(n_alpha):
            for j in range(n_beta):
                rect = QRectF(x0 + j * CELL_W, y0 + (n_alpha - 1 - i) * CELL_H, CELL_W, CELL_H)
                if np.isnan(amap.accuracy[i, j]):
                    p.fillRect(rect, QColor(220, 220, 220))
                    continue
                c = colours[i, j]
                p.fillRect(rect, QColor(int(c[0]), int(c[1]), int(c[2])))
                if amap.accuracy[i, j] < 0.995:  # below the paper's best: hatch it
                    p.setPen(QPen(QColor(255, 255, 255, 150), 1))
                    p.drawLine(rect.bottomLeft(), rect.topRight())
        p.setPen(QColor("black"))
        p.drawRect(QRectF(x0, y0, panel_w, panel_h))
        p.drawText(QRectF(x0 - 40, y0 - 52, panel_w + 80, 16), Qt.AlignmentFlag.AlignHCenter, label)
        p.drawText(
            QRectF(x0 - 40, y0 - 36, panel_w + 80, 16),
            Qt.AlignmentFlag.AlignHCenter,
            f"accuracy: worst {amap.worst * 100:.2f} %, median "
            f"{np.nanmedian(amap.accuracy) * 100:.2f} %",
        )
        p.drawText(
            QRectF(x0 - 40, y0 - 20, panel_w + 80, 16),
            Qt.AlignmentFlag.AlignHCenter,
            f"|error| per point: p50 {amap.error_mm(50):.1f} mm, p95 {amap.error_mm(95):.1f} mm",
        )
        for j in range(0, n_beta + 1, 2):
            beta = (
                amap.beta_deg[0]
                - (amap.beta_deg[1] - amap.beta_deg[0]) / 2
                + j * (amap.beta_deg[1] - amap.beta_deg[0])
            )
            p.drawText(
                QRectF(x0 + j * CELL_W - 20, y0 + panel_h + 4, 40, 14),
                Qt.AlignmentFlag.AlignHCenter,
                f"{beta:g}°",
            )
        p.drawText(
            QRectF(x0, y0 + panel_h + 20, panel_w, 14),
            Qt.AlignmentFlag.AlignHCenter,
            "β (LIDAR angle)",
        )
        for i in range(0, n_alpha, 5):
            y = y0 + (n_alpha - 1 - i) * CELL_H
            p.drawText(
                QRectF(x0 - 40, y, 34, CELL_H),
                Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter,
                f"{amap.alpha_deg[i]:g}°",
            )
        p.save()
        p.translate(x0 - 52, y0 + panel_h / 2)
        p.rotate(-90)
        p.drawText(QRectF(-80, -8, 160, 16), Qt.AlignmentFlag.AlignHCenter, "α (mirror tilt)")
        p.restore()

    # colour bar with the paper's range
    bx, by, bw, bh = width - 180, MARGIN_T, 18, panel_h
    values = np.linspace(HIGH, LOW, bh)
    colours = _colours(values)
    for row, c in enumerate(colours):
        p.fillRect(QRectF(bx, by + row, bw, 1), QColor(int(c[0]), int(c[1]), int(c[2])))
    p.setPen(QColor("black"))
    p.drawRect(QRectF(bx, by, bw, bh))
    for v, text in (
        (1.0, "100 %"),
        (0.995, "99.5 % paper best"),
        (0.98, "98 %"),
        (0.96, "96 % paper worst"),
        (0.95, "≤ 95 %"),
    ):
        y = by + (HIGH - v) / (HIGH - LOW) * bh
        p.drawLine(int(bx + bw), int(y), int(bx + bw + 4), int(y))
        p.drawText(
            QRectF(bx + bw + 6, y - 7, 160, 14),
            Qt.AlignmentFlag.AlignLeft | Qt.AlignmentFlag.AlignVCenter,
            text,
        )
    p.drawText(
        QRectF(MARGIN_L, height - 30, width - MARGIN_L, 16),
        Qt.AlignmentFlag.AlignLeft,
        "cells below 99.5 % are hatched; grey: no point. Accuracy = 1 − |mean measured − true| / "
        "true distance.",
    )
    p.end()
    if not image.save(path):
        raise OSError(f"could not write {path}")
    del app


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.accuracy_figure")
    parser.add_argument("out")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sweeps", type=int, default=12)
    args = parser.parse_args(argv)
    from backend.sim.accuracy import experiment

    result = experiment(args.seed, sweeps=args.sweeps)
    draw(
        result["before"],
        result["after"],
        args.out,
        f"Accuracy over the scan window — virtual rig with the 'typical' errors, seed {args.seed}, "
        f"walls at 1/2/3 m + a box, {args.sweeps} sweeps",
    )
    print(
        f"{args.out}: before worst {result['before'].worst:.4f}, after worst "
        f"{result['after'].worst:.4f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
