"""USB Insertion: insert a held USB-A style plug into a keyed port with tight clearance."""

from __future__ import annotations

import mujoco

from tacbench.tasks._insertion import InsertionTask
from tacbench.tasks.registry import register_task


@register_task
class UsbInsertion(InsertionTask):
    """Insert the USB-A style plug held in the gripper into the port.

    **Task**: the plug is a housing (16 x 8 x 30 mm, gripped on its broad faces) ending in a
    metal tip of 12.0 x 4.5 mm, 12 mm long, with a 3.0 x 1.0 mm key ridge on one broad face. The
    port (mouth 30 mm above the table) is a 12.3 x 4.8 mm slot, 0.15 mm clearance per side,
    15 mm deep, with a 3.6 x 1.3 mm notch for the key, so the plug enters only one way round.

    **Randomizations** (episode seed): port x in [0.48, 0.58] m, y in [-0.10, 0.10] m, yaw in
    [-pi/4, pi/4]; in-hand pose: tip 16-21 mm beyond the fingertips, +-2 mm along the pad width, tilt
    +-0.17 rad about the closing axis; start +-20 mm beside and 40-70 mm above the mouth; hand
    yaw +-0.15 rad about the port's keyed orientation.

    **Success**: tip at least 8 mm inside the port and within 3 mm of its axis, held for 0.5 s.

    **Dense reward / expert**: as :class:`~tacbench.tasks.peg_insertion.PegInsertion` (terms
    and the depth gate in :class:`~tacbench.tasks._insertion.InsertionTask`; per step -0.5 to 4,
    5 on success; depth full at 8 mm; no term rewards the keyed yaw before the tip enters);
    the expert also turns the plug to the port's keyed orientation.

    **Touch phase**: as peg insertion, with a tighter fit: the in-hand tilt must be corrected to
    within about 0.02 rad for the tip to enter, and the tip is hidden inside the port.

    **State** (``obs_state``): ``socket_pos`` (3), the port mouth's centre, and ``socket_yaw``
    (2), (cos, sin) of the port's yaw (keyed: no symmetry). Excluded: the plug's pose, which
    would reveal its in-hand offset and tilt (touch only).
    """

    name = "usb_insertion"
    TIP = (0.0120, 0.0045, 0.012)
    HOUSING = (0.016, 0.008, 0.030)
    KEY = (0.0030, 0.0010)
    CLEARANCE = 0.00015
    SOCKET_DEPTH = 0.015
    SUCCESS_DEPTH = 0.008
    GRASP_HALF_WIDTH = HOUSING[1] / 2
    PLUG_PROTRUSION = (0.016, 0.021)
    SYMMETRY = 1
    STATE_FIELDS = (("socket_pos", 3), ("socket_yaw", 2))

    def build_plug(self, body: mujoco.MjsBody) -> None:
        tx, ty, tz = self.TIP
        hx, hy, hz = self.HOUSING
        metal, plastic = [0.75, 0.75, 0.78, 1], [0.1, 0.1, 0.12, 1]
        tip = body.add_geom(name="usb_tip", type=mujoco.mjtGeom.mjGEOM_BOX, size=[tx / 2, ty / 2, tz / 2],
                            pos=[0, 0, tz / 2], rgba=metal, friction=[0.3, 0.005, 0.0001])
        tip.mass = 0.004
        key = body.add_geom(name="usb_key", type=mujoco.mjtGeom.mjGEOM_BOX,
                            size=[self.KEY[0] / 2, self.KEY[1] / 2, tz / 2],
                            pos=[0, ty / 2 + self.KEY[1] / 2, tz / 2], rgba=metal, friction=[0.3, 0.005, 0.0001])
        key.mass = 0.0005
        # The pads close along the plug's y axis (its 8 mm thickness).
        housing = body.add_geom(name="usb_housing", type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx / 2, hy / 2, hz / 2],
                                pos=[0, 0, tz + hz / 2], rgba=plastic, friction=[0.8, 0.01, 0.0001], condim=4)
        housing.mass = 0.012

    def build_socket(self, spec: mujoco.MjSpec, body: mujoco.MjsBody) -> None:
        tx, ty, _ = self.TIP
        c = self.CLEARANCE
        w, h = tx + 2 * c, ty + 2 * c
        grey = [0.35, 0.37, 0.42, 1]
        kx, ky = self.KEY[0] + 2 * c + 0.0003, self.KEY[1] + 2 * c
        # Main slot with the key notch cut into its +y wall: the +y wall is split around the notch.
        frame = 0.006
        d = self.SOCKET_DEPTH
        for sgn in (1.0, -1.0):  # +-x walls
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[frame / 2, h / 2 + ky + frame, d / 2],
                          pos=[sgn * (w / 2 + frame / 2), 0, -d / 2], rgba=grey, friction=[0.3, 0.005, 0.0001])
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[w / 2, frame / 2, d / 2],
                      pos=[0, -(h / 2 + frame / 2), -d / 2], rgba=grey, friction=[0.3, 0.005, 0.0001])
        side = (w - kx) / 4  # half-length of each +y wall segment beside the notch
        for sgn in (1.0, -1.0):
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[side, ky / 2, d / 2],
                          pos=[sgn * (kx / 2 + side), h / 2 + ky / 2, -d / 2], rgba=grey,
                          friction=[0.3, 0.005, 0.0001])
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[w / 2, frame / 2, d / 2],
                      pos=[0, h / 2 + ky + frame / 2, -d / 2], rgba=grey, friction=[0.3, 0.005, 0.0001])
        # Bottom and a pedestal down to the table.
        rest = self.SOCKET_TOP - d
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[w / 2 + frame, h / 2 + ky + frame, rest / 2],
                      pos=[0, 0, -d - rest / 2], rgba=[0.25, 0.27, 0.32, 1])
