"""`mirrorscan` arguments: each mistake is one line on stderr and exit code 2, before anything
runs — values, output paths, link types, the display (app/main.py, app/display.py)."""
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from app.display import display_problem
from app.main import main, output_problem, parse_args
from backend.links import SCHEMES

ROOT = Path(__file__).resolve().parents[1]


def refused(argv, capsys) -> str:
    """The one stderr line of a command line that must exit 2 before running."""
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mirrorscan: "), err
    return err[0]


@pytest.mark.parametrize("text,what", [
    ("1e400", "not a finite number of seconds"), ("inf", "not a finite number of seconds"),
    ("nan", "not a finite number of seconds"), ("0", "more than 0"), ("-3", "more than 0"),
    ("soon", "not a number of seconds"),
])
def test_duration_must_be_a_finite_positive_number(text, what, capsys):
    line = refused(["--headless", "--duration", text], capsys)
    assert "--duration" in line and what in line and repr(text) in line


def test_quit_after_fits_a_qt_timer(capsys):
    assert "at most" in refused(["--quit-after", "1e300"], capsys)
    assert parse_args(["--quit-after", "86400"]).quit_after == 86400


@pytest.mark.parametrize("text", ["fast", "0", "-1", "inf", "nan", "", "maximum"])
def test_speed_is_a_factor_or_max(text, capsys):
    line = refused(["--headless", "--duration", "1", "--speed", text], capsys)
    assert "--speed" in line and "'max'" in line and repr(text) in line


@pytest.mark.parametrize("text,value", [("max", "max"), ("MAX", "max"), ("2.5", 2.5), ("1", 1.0)])
def test_speed_accepts_factors_and_max(text, value):
    assert parse_args(["--headless", "--duration", "1", "--speed", text]).speed == value


def test_speed_seed_scene_only_for_links_with_a_clock(capsys):
    assert "--speed only applies to sim://" in refused(
        ["--link", "tcp://h:1", "--speed", "2"], capsys
    )
    assert (
        main(["--headless", "--duration", "1", "--link", "tcp://127.0.0.1:1", "--seed", "2"]) == 2
    )
    assert "--seed only applies" in capsys.readouterr().err


def test_headless_only_flags_name_themselves_in_grammar(capsys):
    assert refused(["--duration", "3"], capsys).startswith(
        "mirrorscan: --duration only applies with --headless"
    )
    line = refused(["--duration", "3", "--report", "/tmp/r.json"], capsys)
    assert "--duration, --report only apply with --headless" in line


def test_replay_needs_no_duration_but_others_do(capsys, tmp_path):
    assert parse_args(["--headless", "--link", "replay://x.bin"]).duration is None
    assert "--duration" in refused(["--headless", "--link", "sim://demo"], capsys)


def test_help_lists_every_link_type_of_the_registry(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    assert len(SCHEMES) >= 6
    for scheme, link_type in SCHEMES.items():
        assert f"{scheme}://" in text and link_type.example in text, scheme
    assert "avr://" in text


# -- output paths, checked before the run ---------------------------------------------------
@pytest.fixture
def bad_paths(tmp_path):
    a_file = tmp_path / "plain.txt"
    a_file.write_text("not a directory")
    return {
        "missing directory": (str(tmp_path / "no" / "such" / "dir" / "out"), "no such directory"),
        "under a file": (str(a_file / "out"), "is not a directory"),
        "a directory": (str(tmp_path), "is a directory"),
    }


@pytest.mark.parametrize(
    "flag,case",
    [
        (flag, case)
        for flag in ("report", "points", "capture")
        for case in ("missing directory", "under a file", "a directory")
        if (flag, case) != ("points", "a directory")  # np.save writes DIR.npy then, which is fine
    ],
)
def test_output_paths_are_checked_before_the_run(flag, case, bad_paths, capsys):
    path, what = bad_paths[case]
    # --speed 1 would run 30 s of real time: the error must come first
    line = refused(["--headless", "--duration", "30", "--speed", "1", f"--{flag}", path], capsys)
    assert f"--{flag} {path}" in line and what in line


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root may write anywhere")
def test_unwritable_directory_is_refused(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    line = refused(["--headless", "--duration", "30", "--report", str(locked / "r.json")], capsys)
    assert "cannot write" in line


def test_the_path_check_leaves_nothing_behind(tmp_path):
    existing = tmp_path / "old.json"
    existing.write_text("kept")
    assert output_problem(str(tmp_path / "new.json")) is None
    assert output_problem(str(existing)) is None
    assert (
        sorted(p.name for p in tmp_path.iterdir()) == ["old.json"]
        and existing.read_text() == "kept"
    )


@pytest.mark.parametrize(
    "name,what", [("shot.xyz", "unknown image type '.xyz'"), ("shot", "no suffix")]
)
def test_screenshot_suffix_must_name_an_image_type(name, what, tmp_path, capsys):
    line = refused(["--screenshot", str(tmp_path / name)], capsys)
    assert what in line and ".png" in line and ".jpg" in line


def test_screenshot_into_a_missing_directory_is_refused(tmp_path, capsys):
    assert "no such directory" in refused(
        ["--screenshot", str(tmp_path / "no" / "shot.jpg")], capsys
    )


def test_readme_examples_write_outside_the_checkout():
    """Running the README's examples must not leave report.json & co. in the repository."""
    # the example commands: the indented (code) lines
    text = "\n".join(
        line for line in (ROOT / "README.md").read_text().splitlines() if line.startswith("    ")
    )
    outputs = re.findall(r"--(?:report|capture|points|screenshot)\s+(\S+)", text)
    assert len(outputs) >= 3
    for path in outputs:
        assert path.startswith("/tmp/"), path
    for uri in re.findall(r"replay://(\S+)", text):
        assert uri.startswith("/tmp/"), uri


# -- the display -----------------------------------------------------------------------------
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="X11/Wayland probing is for Linux")
@pytest.mark.parametrize(
    "env,what",
    [
        ({}, "DISPLAY is not set"),
        ({"DISPLAY": ":4711"}, "cannot open the X display ':4711'"),
        ({"DISPLAY": "not a display"}, "cannot open the X display"),
        (
            {"WAYLAND_DISPLAY": "wayland-4711", "XDG_RUNTIME_DIR": "/nonexistent"},
            "cannot reach the Wayland display",
        ),
        ({"DISPLAY": ":4711", "QT_QPA_PLATFORM": "wayland"}, "WAYLAND_DISPLAY is not set"),
        ({"QT_QPA_PLATFORM": "offscreen"}, None),
        ({"QT_QPA_PLATFORM": "vnc:size=800x600"}, None),
    ],
)
def test_display_problems_are_named(env, what):
    assert not Path("/tmp/.X11-unix/X4711").exists()
    problem = display_problem(env)
    if what is None:
        assert problem is None
    else:
        assert what in problem


def gui_env(**changes):
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM")
    }
    env.update(changes)
    return env


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="X11 is for Linux")
@pytest.mark.parametrize("env,what", [({}, "DISPLAY is not set"),
                                      ({"DISPLAY": ":4711"}, "cannot open the X display ':4711'")])
def test_terminal_without_a_usable_display_exits_2_in_one_line(env, what, tmp_path):
    """Before the check Qt aborted (exit 134) on a stale DISPLAY, and exit was 1 without one."""
    result = subprocess.run(
        [sys.executable, "-m", "app.main", "--quit-after", "1"],
        capture_output=True,
        text=True,
        timeout=60,
        env=gui_env(HOME=str(tmp_path), XDG_CONFIG_HOME=str(tmp_path), **env),
    )
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and what in lines[0] and "--headless" in lines[0], result.stderr


def test_typed_options_pass_each_link_only_the_options_it_takes():
    from app.options import headless_options, link_choice, terminal_options

    def link(argv):
        return link_choice(parse_args(argv))

    assert link(
        ["--link", "sim://demo", "--scene", "s.json", "--seed", "4", "--speed", "max"]
    ).kwargs() == {"scene": "s.json", "seed": 4, "speed": "max"}
    assert link(["--link", "replay://x.bin", "--speed", "2"]).kwargs() == {"speed": 2.0}
    assert link(["--link", "tcp://h:1"]).kwargs() == {}
    tcp = link(["--link", "tcp://h:1", "--scene", "s.json"])
    assert (
        tcp.kwargs() == {}
        and tcp.problem() == "--scene only applies to sim:// and avr:// links, not tcp://h:1"
    )
    assert link(["--link", "sim://demo", "--scene", "s.json"]).problem() is None
    run = headless_options(
        parse_args(["--headless", "--duration", "2", "--link", "sim://demo", "--seed", "1"])
    )
    assert (run.uri, run.duration, run.link_options, run.autonomous) == (
        "sim://demo",
        2.0,
        {"seed": 1},
        False,
    )
    window = terminal_options(parse_args(["--quit-after", "3", "--backend-process"]))
    assert (window.quit_after, window.backend_process, window.link.uri) == (3.0, True, "sim://demo")


@pytest.mark.parametrize("argv,own_process", [
    ([], os.name == "posix"),                      # the default where the OS allows it
    (["--backend-process"], True),
    (["--in-process"], False),
    (["--record", "run.mcap"], os.name == "posix"),  # recorded in the backend's process then
    (["--in-process", "--foxglove", "8765"], False),
    (["--headless", "--duration", "1"], False),
])
def test_where_the_backend_runs(argv, own_process, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert parse_args(argv).backend_process is own_process
