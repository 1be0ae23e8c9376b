"""sim:// pacing and determinism. The link is tested with a small stand-in robot (so these
tests pin the link's own behaviour), and with the real VirtualRobot on the demo scene."""
import time

import pytest
from linksupport import CollectingSink

from backend.links import LinkError, LinkState, open_link
from backend.links.sim import SimLink


class EchoRobot:
    """Stand-in robot: each step emits its time in ms, and echoes what it received (tagged)."""

    mount = None

    def __init__(self):
        self.time = 0.0
        self.steps = 0
        self._heard = b""

    def receive(self, data):
        self._heard += data

    def step(self, dt):
        self.steps += 1
        self.time = self.steps * dt
        out = b"t%d;" % round(self.time * 1000)
        if self._heard:
            out += b"heard:" + self._heard + b";"
            self._heard = b""
        return out


class TalkingSink(CollectingSink):
    """Writes to the link from its tick, as the session does (deterministic commands)."""

    def __init__(self):
        super().__init__()
        self.link = None

    def on_tick(self, t):
        super().on_tick(t)
        if round(t * 1000) % 200 == 0:
            self.link.write(b"hb%d" % round(t * 1000))


def run_echo(speed, seconds=1.0):
    link = SimLink("sim://test", EchoRobot(), "test", speed=speed)
    sink = TalkingSink()
    sink.link = link
    link.stop_at = seconds
    link.start(sink)
    assert link.wait(10.0)
    link.close()
    return sink


def test_steps_ticks_and_downlink_at_max_speed():
    sink = run_echo(speed=0)
    assert len(sink.chunks) == 100 and len(sink.ticks) == 100
    assert sink.chunks[0] == (pytest.approx(0.01), b"t10;")
    # a write made on the tick at t=200 ms reaches the robot in the next step
    assert b"t210;heard:hb200;" in sink.data
    assert sink.states[-1] == (LinkState.CLOSED, "end time reached")


def test_same_bytes_at_any_speed():
    fast = run_echo(speed=0, seconds=0.3)
    paced = run_echo(speed=10, seconds=0.3)  # 30 ms of wall time
    assert bytes(fast.data) == bytes(paced.data)
    assert [t for t, _ in fast.chunks] == [t for t, _ in paced.chunks]


def test_pacing_follows_wall_clock():
    start = time.perf_counter()
    run_echo(speed=5, seconds=0.5)  # 0.5 simulated s at 5x ≈ 0.1 s wall
    assert time.perf_counter() - start >= 0.09


def test_paused_until_resumed():
    link = SimLink("sim://test", EchoRobot(), "test", speed=0, autostart=False)
    sink = CollectingSink()
    link.stop_at = 0.05
    link.start(sink)
    assert not link.wait(0.05) and link.clock() == 0.0
    link.resume()
    assert link.wait(5.0) and link.clock() == pytest.approx(0.05)


@pytest.mark.parametrize(
    "uri,what",
    [
        ("sim://demo?speed=fast!", "bad speed"),
        ("sim://demo?seed=x", "bad seed"),
        ("sim://demo?speed=-1", "bad speed"),
        ("sim://demo?autostart=maybe", "autostart"),
    ],
)
def test_bad_options(uri, what):
    with pytest.raises(LinkError, match=what):
        open_link(uri)


def test_demo_link_exposes_robot_and_the_scenes_rig(tmp_path):
    from backend.session import RobotSession
    from backend.sim import VirtualRobot, load_scene
    from backend.sim.scene import SCENES_DIR

    link = open_link("sim://demo?seed=4&speed=max")
    assert isinstance(link.robot, VirtualRobot) and link.robot.seed == 4 and link.speed == 0
    assert link.mount == load_scene("demo").mount and link.mount.x != 0  # the demo rig sits forward
    assert RobotSession(link).mount is link.mount
    # a scene file by path, and --scene overriding the URI's scene
    scene_file = tmp_path / "room.json"
    scene_file.write_text((SCENES_DIR / "demo.json").read_text())
    assert open_link(f"sim://{scene_file}").scene_name == "room"
    assert open_link("sim://demo", scene=str(scene_file)).scene_name == "room"
