"""Plug Insertion: insert a held two-prong power plug into a wall-style socket."""

from __future__ import annotations

import mujoco

from tacbench.tasks._insertion import InsertionTask, add_slot
from tacbench.tasks.registry import register_task


@register_task
class PlugInsertion(InsertionTask):
    """Insert the two-prong plug held in the gripper into the socket.

    **Task**: a plug body (30 x 14 x 24 mm, gripped on its 14 mm sides) carries two flat prongs
    (6.3 x 1.5 mm, 14 mm long, centres 12.7 mm apart, as a North American type A plug). The
    socket face (mouth 30 mm above the table) has two slots of 6.7 x 1.9 mm (0.2 mm clearance
    per side), 16 mm deep. The plug is non-polarised: it fits either way round (half-turn
    symmetric), and both prongs must line up at once.

    **Randomizations** (episode seed): socket x in [0.48, 0.58] m, y in [-0.10, 0.10] m, yaw in
    [-pi/4, pi/4]; in-hand pose: prong tips 17-22 mm beyond the fingertips, +-2 mm along the pad width,
    tilt +-0.17 rad about the closing axis; start +-20 mm beside and 40-70 mm above the socket;
    hand yaw +-0.15 rad about the nearer of the two insertion orientations.

    **Success**: prong tips at least 8 mm inside the slots (plug centre within 3 mm of the
    socket axis), held for 0.5 s.

    **Dense reward / expert**: as :class:`~tacbench.tasks.peg_insertion.PegInsertion` (terms
    and the depth gate in :class:`~tacbench.tasks._insertion.InsertionTask`; per step -0.5 to 4,
    5 on success; depth full at 8 mm; the axis error ignores the yaw, so either orientation
    scores alike); the expert turns the plug to the nearer of the two valid orientations.

    **Touch phase**: both prongs are hidden by the plug body and the socket face at entry; the
    in-hand tilt, felt by the pads, must be corrected for both prongs to enter.

    **State** (``obs_state``): ``socket_pos`` (3), the socket face's centre, and
    ``socket_yaw`` (2), (cos, sin) of twice its yaw (half-turn symmetric). Excluded: the plug's
    pose, which would reveal its in-hand offset and tilt (touch only).
    """

    name = "plug_insertion"
    PRONG = (0.0063, 0.0015, 0.014)
    SPACING = 0.0127
    BODY = (0.030, 0.014, 0.024)
    CLEARANCE = 0.0002
    SOCKET_DEPTH = 0.016
    SUCCESS_DEPTH = 0.008
    GRASP_HALF_WIDTH = BODY[1] / 2
    PLUG_PROTRUSION = (0.017, 0.022)
    SYMMETRY = 2
    STATE_FIELDS = (("socket_pos", 3), ("socket_yaw", 2))

    def build_plug(self, body: mujoco.MjsBody) -> None:
        px, py, pz = self.PRONG
        bx, by, bz = self.BODY
        brass = [0.8, 0.65, 0.3, 1]
        for sgn in (1.0, -1.0):
            g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[py / 2, px / 2, pz / 2],
                              pos=[sgn * self.SPACING / 2, 0, pz / 2], rgba=brass, friction=[0.3, 0.005, 0.0001])
            g.mass = 0.002
        g = body.add_geom(name="plug_body", type=mujoco.mjtGeom.mjGEOM_BOX, size=[bx / 2, by / 2, bz / 2],
                          pos=[0, 0, pz + bz / 2], rgba=[0.92, 0.92, 0.9, 1], friction=[0.8, 0.01, 0.0001],
                          condim=4)
        g.mass = 0.02

    def build_socket(self, spec: mujoco.MjSpec, body: mujoco.MjsBody) -> None:
        px, py, _ = self.PRONG
        c = self.CLEARANCE
        ivory = [0.85, 0.83, 0.76, 1]
        slot = (py + 2 * c, px + 2 * c)  # prongs are thin along the socket x axis
        for sgn in (1.0, -1.0):
            add_slot(body, (sgn * self.SPACING / 2, 0.0), slot, self.SOCKET_DEPTH, frame=0.004, rgba=ivory)
        # Fill between and around the two slots so the face is solid.
        gap = self.SPACING - slot[0] - 2 * 0.004
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[gap / 2, slot[1] / 2 + 0.004, self.SOCKET_DEPTH / 2],
                      pos=[0, 0, -self.SOCKET_DEPTH / 2], rgba=ivory)
        rest = self.SOCKET_TOP - self.SOCKET_DEPTH
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.02, 0.012, rest / 2],
                      pos=[0, 0, -self.SOCKET_DEPTH - rest / 2], rgba=[0.7, 0.68, 0.62, 1])
