"""MJCF model of an insect, built from its spec with dm_control.mjcf.

Units: mm, mg, ms (see :mod:`mjhover.units`). World frame: x forward, y left, z up. The
``body`` frame sits at the body's centre of mass (wings excluded) and coincides with the world
frame at the hover reference attitude; the body's long axis is inclined at the body angle chi
inside it. Each wing is one body with three hinges at its root, in the order stroke,
deviation, pitch (axes in :mod:`mjhover.kinematics`), each driven by a motor actuator of the
same name. The body has planar sagittal joints (``x``, ``z`` slides and a ``pitch`` hinge about
-y, positive nose-up) or a free joint.

Every model carries the mjhover marker, a custom numeric field ``mjhover`` of two values: the
marker's version and the attachment stamp, 0 in the MJCF. :func:`mjhover.handler.attach`
writes a fresh nonzero stamp into the compiled model, so that a copy of an attached model
(``copy.deepcopy``, ``pickle``, ``mj_copyModel``) is recognised as one and refused when it is
stepped unattached, while a model being compiled (stamp 0) is not
(docs/design.md#17-the-model-table).

``write_assets()`` regenerates ``assets/<insect>.xml`` (free body) and
``assets/<insect>_planar.xml``; a test checks the committed files match.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Literal

import numpy as np

from mjhover.gl import quiet_backend_probe

with quiet_backend_probe():   # dm_control picks its GL backend on import; nothing renders here
    from dm_control import mjcf

from mjhover.io import write_text_atomic
from mjhover.kinematics import JOINT_AXES, SIDES, SPAN_SIGN, USERDATA_SIZE
from mjhover.planform import WING_THICKNESS_OVER_R, planform, wing_inertia
from mjhover.spec import BUILTIN_INSECTS, InsectSpec, load_spec
from mjhover.units import M_PER_S2_TO_MM_PER_MS2, period_ms

BodyJoints = Literal["planar", "free"]
WING_JOINTS = ("stroke", "deviation", "pitch")
MARKER = "mjhover"     # the custom numeric field: (MARKER_VERSION, attachment stamp)
MARKER_VERSION = 1


def _quat_about_y(angle: float) -> np.ndarray:
    return np.array([np.cos(angle / 2), 0.0, np.sin(angle / 2), 0.0])


def wing_root_position(spec: InsectSpec, side: str) -> np.ndarray:
    """Wing root in the body frame (mm): on the body axis at l1 from the CoM, offset sideways."""
    chi = np.radians(spec.kinematics.body_angle_deg)
    l1 = spec.body.wing_root_offset_body_lengths * spec.body.length_mm
    half_sep = 0.5 * spec.body.wing_root_separation_mm
    return np.array([l1 * np.cos(chi), SPAN_SIGN[side] * half_sep, l1 * np.sin(chi)])


def body_inertia(spec: InsectSpec) -> tuple[float, np.ndarray]:
    """Body mass (mg) and principal inertias (mg mm^2) of the solid ellipsoid, long axis first."""
    m = spec.body_mass_mg
    a, b = 0.5 * spec.body.length_mm, 0.5 * spec.body.diameter_mm
    return m, np.array([2 * m * b * b / 5, m * (a * a + b * b) / 5, m * (a * a + b * b) / 5])


def build_mjcf(spec: InsectSpec, body_joints: BodyJoints = "free",
               integrator: str = "RK4") -> mjcf.RootElement:
    """The insect as an mjcf.RootElement (not yet compiled).

    ``integrator`` other than RK4 is for numerical checks only (see mjhover.simulator).
    """
    if body_joints not in ("planar", "free"):
        raise ValueError(f"body_joints: {body_joints!r} is not one of planar, free")
    root = mjcf.RootElement(model=f"{spec.name}_{body_joints}")
    root.compiler.angle = "radian"
    root.compiler.inertiafromgeom = "false"
    root.compiler.autolimits = True
    period = period_ms(spec.kinematics.frequency_hz)
    root.option.timestep = period / spec.simulation.steps_per_wingbeat
    root.option.gravity = [0.0, 0.0, -spec.simulation.gravity_m_s2 * M_PER_S2_TO_MM_PER_MS2]
    root.option.integrator = integrator
    root.option.flag.contact = "disable"
    # MuJoCo would silently reset a blown-up state and carry on; let NaN show instead
    root.option.flag.autoreset = "disable"
    root.size.nuserdata = USERDATA_SIZE
    root.custom.add("numeric", name=MARKER, data=[MARKER_VERSION, 0])
    length = spec.body.length_mm
    root.visual.map.znear = 0.01
    root.visual.map.zfar = 1000
    root.visual.quality.shadowsize = 0
    root.asset.add("texture", name="sky", type="skybox", builtin="gradient",
                   rgb1=[0.6, 0.75, 0.9], rgb2=[0.95, 0.97, 1.0], width=64, height=64)
    root.worldbody.add("light", name="sun", directional=True, pos=[0, 0, 10 * length],
                       dir=[0, 0.3, -1], castshadow=False)

    body = root.worldbody.add("body", name="body")
    if body_joints == "planar":
        body.add("joint", name="x", type="slide", axis=[1, 0, 0])
        body.add("joint", name="z", type="slide", axis=[0, 0, 1])
        body.add("joint", name="pitch", type="hinge", axis=[0, -1, 0])
    else:
        body.add("freejoint", name="root")
    chi = np.radians(spec.kinematics.body_angle_deg)
    mass, principal = body_inertia(spec)
    axis_quat = _quat_about_y(-chi)   # long axis (x) tilted nose-up by chi
    body.add("inertial", pos=[0, 0, 0], mass=mass, diaginertia=principal, quat=axis_quat)
    body.add("geom", name="body", type="ellipsoid", quat=axis_quat, contype=0, conaffinity=0,
             size=[0.5 * length, 0.5 * spec.body.diameter_mm, 0.5 * spec.body.diameter_mm],
             rgba=[0.45, 0.3, 0.15, 1])
    body.add("camera", name="track", mode="trackcom", pos=[0, -4 * length, 0.3 * length],
             xyaxes=[1, 0, 0, 0, 0, 1])

    strips = planform(spec)
    beta = np.radians(spec.kinematics.stroke_plane_angle_deg)
    thickness = 0.5 * WING_THICKNESS_OVER_R * spec.wing.length_mm   # box half-size
    for side in SIDES:
        sign = SPAN_SIGN[side]
        wing = body.add("body", name=f"{side}_wing", pos=wing_root_position(spec, side),
                        quat=_quat_about_y(beta))
        for joint, axis in zip(WING_JOINTS, JOINT_AXES[side], strict=True):
            wing.add("joint", name=f"{side}_{joint}", type="hinge", axis=axis)
        inertia = wing_inertia(spec, strips, sign)
        tensor = inertia.inertia_mg_mm2
        wing.add("inertial", pos=inertia.centre_mm, mass=inertia.mass_mg,
                 fullinertia=[tensor[0, 0], tensor[1, 1], tensor[2, 2], tensor[0, 1],
                              tensor[0, 2], tensor[1, 2]])
        x_mid = strips.chord_point(0.5)
        for i, (r, c) in enumerate(zip(strips.radius_mm, strips.chord_mm, strict=True)):
            wing.add("geom", name=f"{side}_strip{i}", type="box", contype=0, conaffinity=0,
                     pos=[x_mid[i], sign * r, 0.0],
                     size=[0.5 * c, 0.5 * strips.width_mm, thickness],
                     rgba=[0.75, 0.8, 0.9, 0.8])
        for joint in WING_JOINTS:
            root.actuator.add("motor", name=f"{side}_{joint}", joint=f"{side}_{joint}",
                              gear=[1.0])
    return root


def stamp_address(model) -> int | None:
    """Where a compiled model keeps its attachment stamp (an index into ``numeric_data``), or
    None for a model without the mjhover marker."""
    for i in range(model.nnumeric):
        if model.numeric(i).name == MARKER and model.numeric_size[i] >= 2:
            return int(model.numeric_adr[i]) + 1
    return None


def attachment_stamp(model) -> float:
    """The model's attachment stamp: 0 for a model never attached (or unmarked), else the
    stamp of the attachment it was made from (itself or, for a copy, the original's)."""
    address = stamp_address(model)
    return 0.0 if address is None else float(model.numeric_data[address])


def model_xml(spec: InsectSpec, body_joints: BodyJoints = "free", integrator: str = "RK4") -> str:
    """MJCF text of the insect, loadable with ``mujoco.MjModel.from_xml_string``."""
    return build_mjcf(spec, body_joints, integrator).to_xml_string(precision=12)


def asset_path(name: str, body_joints: BodyJoints, directory: Path | None = None) -> Path:
    """Path of a built-in insect's MJCF file: the package data (``assets/`` in a checkout)."""
    directory = directory or Path(str(resources.files("mjhover.assets")))
    suffix = "" if body_joints == "free" else f"_{body_joints}"
    return directory / f"{name}{suffix}.xml"


def write_assets(directory: Path | None = None) -> list[Path]:
    """Regenerate the committed MJCF files of the built-in insects (a developer step)."""
    written = []
    for name in BUILTIN_INSECTS:
        spec = load_spec(name)
        for joints in ("free", "planar"):
            path = asset_path(name, joints, directory)
            write_text_atomic(path, model_xml(spec, joints))
            written.append(path)
    return written
