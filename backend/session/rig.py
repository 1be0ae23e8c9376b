"""The rig and profile switch: `set_mount` / `set_profile` from any thread, applied on the
link thread between two batches, so no slice is reconstructed half with the old rig, half
with the new. Points reconstructed with an old rig are dropped rather than mixed in."""
from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from backend.geometry import Mount
    from backend.profile import RobotProfile
    from backend.session.robot import RobotSession


class RigSwitch:
    """A new mount or profile asked for, waiting for the link thread (`apply`)."""

    def __init__(self, session: RobotSession):
        self._s = session
        self.new_mount: Mount | None = None
        self.new_profile: RobotProfile | None = None

    def apply(self) -> None:
        """Switch to what was asked for since the last call (link thread; usually nothing)."""
        if self.new_profile is not None:
            self._switch_profile()
        mount, self.new_mount = self.new_mount, None
        if mount is None:
            return
        s = self._s
        s.mount = mount
        s.profile = replace(s.profile, mount=mount)
        s._forget_points()
        s._event("info", "mounting changed to "
                 + ("upside down" if mount.upside_down else "upright") + ": points cleared")

    def _switch_profile(self) -> None:
        profile, self.new_profile = self.new_profile, None
        if profile is None:
            return
        s = self._s
        s.profile = profile
        s.perception.params = profile.perception_params(s.perception.params)
        s.arbiter.limits = profile.limits
        s.arbiter.set_auto(**profile.auto_params(s.arbiter.policy.params).__dict__)
        s._event("info", f"robot profile {profile.name!r}: {profile.length_m:.2f} × "
                         f"{profile.width_m:.2f} × {profile.height_m:.2f} m, clearance "
                         f"{profile.min_clearance_m:.2f} m, "
                         f"≤ {profile.limits.max_speed_mm_s:.0f} mm/s")
        if profile.mount != s.mount:
            self.new_mount = profile.mount
