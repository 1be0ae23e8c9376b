"""`mirrorscan calibrate` end to end over sim:// links (firmware model, wire, session)."""
from __future__ import annotations

import json
import math

import pytest

from app.main import main
from backend.profile import RobotProfile


def test_calibrate_two_stations_writes_a_rig_the_profile_reads(tmp_path, capsys):
    out = tmp_path / "rig.toml"
    rc = main(
        [
            "calibrate",
            "--link",
            "sim://wall-near",
            "--link",
            "sim://wall-far",
            "--duration",
            "6",
            "--out",
            str(out),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "station 2:" in err and "→" in err
    mount = RobotProfile.load(out).mount  # the [rig] table as written
    # the 'typical' preset's values
    assert math.degrees(mount.tilt_bias) == pytest.approx(1.2, abs=0.15)
    assert mount.servo_scale == pytest.approx(1.03, abs=0.008)
    assert math.degrees(mount.servo_hysteresis) == pytest.approx(0.5, abs=0.08)
    assert math.degrees(mount.mirror_roll) == pytest.approx(-0.5, abs=0.25)


def test_one_station_is_refused_with_the_reason_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "rig.json"
    rc = main(["calibrate", "--link", "sim://wall-far", "--duration", "5", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 3
    assert "refused: " in err and "mirror_offset" in err
    assert not out.exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["--link", "sim://wall-near", "--out", "/nonexistent/dir/rig.json"],
            "--out /nonexistent/dir/rig.json: no such directory",
        ),
        (
            ["--link", "sim://wall-near", "--out", "x.json", "--fix", "wobble"],
            "invalid choice: 'wobble'",
        ),
        (["--out", "x.json"], "the following arguments are required: --link"),
    ],
)
def test_bad_arguments_are_one_line_and_exit_2(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["calibrate", *argv])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and message in err and err.count("\n") == 1


def test_a_bad_link_is_one_line(tmp_path, capsys):
    rc = main(["calibrate", "--link", "sim://no-such-scene", "--out", str(tmp_path / "r.json")])
    err = capsys.readouterr().err
    assert rc == 2 and "no-such-scene" in err and err.count("\n") == 1


def test_json_output_carries_the_rig_and_the_fit(tmp_path):
    from backend.calibration import calibrate
    from backend.calibration_run import write_result
    from backend.sim.accuracy import calibration_data

    cal = calibrate(calibration_data("typical", seed=2))
    path = tmp_path / "rig.json"
    write_result(str(path), cal)
    doc = json.loads(path.read_text())
    mount = RobotProfile.from_dict({"rig": doc["rig"]}).mount
    for name in (
        "tilt_bias",
        "servo_scale",
        "servo_hysteresis",
        "mirror_offset",
        "mirror_yaw",
        "mirror_roll",
    ):
        assert getattr(mount, name) == pytest.approx(getattr(cal.mount, name), rel=1e-12)
    assert set(doc["calibration"]["estimates"]) == {
        "tilt_bias_deg",
        "servo_scale",
        "servo_hysteresis_deg",
        "mirror_offset",
        "mirror_yaw_deg",
        "mirror_roll_deg",
    }
    assert (
        doc["calibration"]["residual_mm"]["rms_after"]
        < doc["calibration"]["residual_mm"]["rms_before"]
    )
