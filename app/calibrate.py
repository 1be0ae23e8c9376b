"""`mirrorscan calibrate` — the rig's calibration from the command line
(backend/calibration_run.py).

    mirrorscan calibrate --link sim://wall-near --link sim://wall-far --out rig.json
    mirrorscan calibrate --link /dev/rfcomm0 --link /dev/rfcomm0 --wait --out rig.toml

Exit codes: 0 written; 2 bad input or a link that cannot be opened (one line); 3 the data
cannot determine the rig (the reason on stderr).
"""
from __future__ import annotations

import argparse
import sys

from backend.calibration import PARAMS, CalibrationRefused, calibrate
from backend.calibration_run import record_station, write_result

EXIT_REFUSED = 3


def build_parser() -> argparse.ArgumentParser:
    from app.main import _Parser, _robot_profile, _seconds  # the main command line's checks

    parser = _Parser(
        prog="mirrorscan calibrate",
        description="Calibrate the mirror rig from scans of a flat wall (docs/geometry.md §8).",
    )
    parser.add_argument(
        "--link",
        metavar="URI",
        action="append",
        required=True,
        help="one station: the robot parked facing a flat wall (give two, at different distances)",
    )
    parser.add_argument(
        "--out",
        metavar="FILE",
        required=True,
        help="the calibrated rig: .json, or .toml ([rig] table)",
    )
    parser.add_argument("--duration", type=_seconds, default=10.0, metavar="S",
                        help="link seconds recorded per station (default 10: two sweeps of 0…30°)")
    parser.add_argument("--fix", metavar="NAME", action="append", default=[], choices=PARAMS,
                        help="hold a parameter at the profile's value (repeatable)")
    parser.add_argument(
        "--robot-profile",
        type=_robot_profile,
        metavar="FILE",
        help="start from this profile's rig (default: the link's, else the demo rig)",
    )
    parser.add_argument(
        "--seed", type=int, help="sim:// and avr://: random seed (one for all stations: one robot)"
    )
    parser.add_argument(
        "--wait", action="store_true", help="wait for Enter before each station after the first"
    )
    return parser


def main(argv=None, out=None) -> int:
    from app.main import output_problem
    from backend.links import LinkError, scheme_of

    out = out or sys.stderr
    parser = build_parser()
    args = parser.parse_args(argv)
    problem = output_problem(args.out)
    if problem:
        parser.error(f"--out {args.out}: {problem}")
    stations, mount = [], None
    try:
        for k, uri in enumerate(args.link):
            if k and args.wait:
                input(
                    f"mirrorscan calibrate: move the robot to station {k + 1} ({uri}) "
                    "and press Enter "
                )
            options = {}
            if scheme_of(uri) in ("sim", "avr"):
                options = {"speed": "max", **({"seed": args.seed} if args.seed is not None else {})}
            obs, station_mount = record_station(
                uri, args.duration, options, args.robot_profile, out
            )
            mount = mount or station_mount
            print(
                f"mirrorscan calibrate: station {k + 1}: {len(obs)} mirrored, "
                f"{obs.planar_beta.size} planar samples",
                file=out,
            )
            stations.append(obs)
        cal = calibrate(
            stations,
            mount,
            fixed=tuple(args.fix),
            progress=lambda f, text: print(
                f"mirrorscan calibrate: {f * 100:3.0f} % {text}", file=out
            ),
        )
    except LinkError as exc:
        print(f"mirrorscan calibrate: {exc}", file=out)
        return 2
    except CalibrationRefused as exc:
        print(f"mirrorscan calibrate: refused: {exc}", file=out)
        return EXIT_REFUSED
    except KeyboardInterrupt:
        print("mirrorscan calibrate: interrupted", file=out)
        return 130
    write_result(args.out, cal)
    report = cal.report()
    for name, value in report["estimates"].items():
        print(f"  {name:22s} {value:10.4f} ± {report['std'][name]:.4f}", file=out)
    print(
        f"mirrorscan calibrate: off the wall rms {cal.rms_before_mm:.1f} mm → "
        f"{cal.rms_after_mm:.1f} mm "
        f"(p95 {cal.p95_before_mm:.1f} → {cal.p95_after_mm:.1f}); wrote {args.out}",
        file=out,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
