"""The command line's choices as typed values: parsed once (app/main.py), then passed on.

`parse_args` gives an argparse Namespace; :func:`headless_options` and
:func:`terminal_options` turn it into the dataclasses the headless run (backend/headless.py)
and the window (app/window.py) take, so neither reads the command line itself.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from backend.headless import HeadlessOptions
from backend.links import DEFAULT_URI, scheme_of

if TYPE_CHECKING:
    from backend.profile import RobotProfile

SCENE_SCHEMES = ("sim", "avr")  # the links that simulate the robot in a scene (--scene, --seed)
SPEED_SCHEMES = ("sim", "avr", "replay")  # the links with a clock of their own (--speed)


@dataclass(frozen=True)
class LinkChoice:
    """The link to open and the options the command line gave for it."""

    uri: str = DEFAULT_URI
    scene: str | None = None
    seed: int | None = None
    speed: float | str | None = None

    @property
    def scheme(self) -> str:
        return scheme_of(self.uri)

    def problem(self) -> str | None:
        """Why these options do not fit the link (one line), or None."""
        if self.scheme not in SCENE_SCHEMES:
            for flag, value in (("--scene", self.scene), ("--seed", self.seed)):
                if value is not None:
                    return f"{flag} only applies to sim:// and avr:// links, not {self.uri}"
        return None

    def kwargs(self) -> dict:
        """``open_link`` keyword options: only those this link's scheme takes, and only set ones."""
        scheme = self.scheme
        options: dict = {}
        if scheme in SCENE_SCHEMES:
            options.update(scene=self.scene, seed=self.seed)
        if scheme in SPEED_SCHEMES:
            options.update(speed=self.speed)
        return {k: v for k, v in options.items() if v is not None}


@dataclass(frozen=True)
class TerminalOptions:
    """What the window is started with (app/window.py run_terminal)."""

    link: LinkChoice = field(default_factory=LinkChoice)
    profile: RobotProfile | None = None
    record: str | None = None  # FILE.mcap
    foxglove: tuple[str, int] | None = None  # (host, port)
    screenshot: str | None = None
    quit_after: float | None = None  # wall seconds
    backend_process: bool = False
    rt_priority: int | None = None


def link_choice(args: argparse.Namespace) -> LinkChoice:
    return LinkChoice(args.link or DEFAULT_URI, args.scene, args.seed, args.speed)


def terminal_options(args: argparse.Namespace) -> TerminalOptions:
    return TerminalOptions(
        link=link_choice(args),
        profile=args.robot_profile,
        record=args.record,
        foxglove=args.foxglove,
        screenshot=args.screenshot,
        quit_after=args.quit_after,
        backend_process=args.backend_process,
        rt_priority=args.rt_priority,
    )


def headless_options(args: argparse.Namespace) -> HeadlessOptions:
    link = link_choice(args)
    return HeadlessOptions(
        uri=link.uri,
        link_options=link.kwargs(),
        duration=args.duration,
        profile=args.robot_profile,
        capture=args.capture,
        record=args.record,
        foxglove=args.foxglove,
        autonomous=args.autonomous,
        goal=args.goal,
        report=args.report,
        points=args.points,
    )
