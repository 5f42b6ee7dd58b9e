"""MJCF model of an insect, built from its spec with dm_control.mjcf.

Units: mm, mg, ms (see :mod:`mjhover.core.units`). World frame: x forward, y left, z up. The
``body`` frame sits at the body's centre of mass (wings excluded) and coincides with the world
frame at the hover reference attitude; the body's long axis is inclined at the body angle chi
inside it. Each wing is one body with three hinges at its root, in the order stroke,
deviation, pitch (axes in :mod:`mjhover.insect.kinematics`), each driven by a motor actuator of the
same name. The body has planar sagittal joints (``x``, ``z`` slides and a ``pitch`` hinge about
-y, positive nose-up) or a free joint.

Every model carries the mjhover marker, a custom numeric field ``mjhover`` of two values: the
marker's version and the attachment stamp, 0 in the MJCF. :func:`mjhover.physics.handler.attach`
writes a fresh nonzero stamp into the compiled model, so that a copy of an attached model
(``copy.deepcopy``, ``pickle``, ``mj_copyModel``) is recognised as one and refused when it is
stepped unattached, while a model being compiled (stamp 0) is not
(docs/design.md#17-the-model-table).

What the model looks like is visual only (massless, collision-free geoms; see VISUAL_GROUP
below): head, thorax and abdomen, wing plates of the beta planform, a ground grid, sky and
light, and two cameras that follow the insect (``track``, ``portrait``).

``write_assets()`` regenerates ``assets/<insect>.xml`` (free body) and
``assets/<insect>_planar.xml``; a test checks the committed files match.
"""

from __future__ import annotations

import functools
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Literal, cast

import numpy as np

from mjhover.core.errors import ParameterError
from mjhover.core.gl import import_dm_control
from mjhover.core.io import assets_folder, write_text_atomic
from mjhover.core.units import M_PER_S2_TO_MM_PER_MS2
from mjhover.insect.circulation import LAG_TERMS
from mjhover.insect.kinematics import JOINT_AXES, SIDES, SPAN_SIGN, USERDATA_SIZE
from mjhover.insect.planform import WING_THICKNESS_OVER_R, Planform
from mjhover.insect.resolved import resolve
from mjhover.spec import BUILTIN_INSECTS, InsectSpec, load_spec

import_dm_control()   # dm_control's GL backend is chosen at its first frame, not here
from dm_control import mjcf  # noqa: E402

BodyJoints = Literal["planar", "free"]
BODIES: tuple[BodyJoints, ...] = ("planar", "free")   # planar sagittal joints, or 6 DoF
WING_JOINTS = ("stroke", "deviation", "pitch")
MARKER = "mjhover"     # the custom numeric field: (MARKER_VERSION, attachment stamp)
MARKER_VERSION = 1
INFLOW_ACTUATOR = "inflow"   # the inflow state's actuator (aero.inflow = "momentum")


def lag_actuator(side: str, term: str) -> str:
    """The name of the actuator of one wing's Wagner-lag term (aero.circulation = "wagner";
    ``term``: "slow" or "fast", mjhover.insect.circulation.LAG_TERMS)."""
    return f"lag_{side}_{term}"

# -- what the model looks like: visual only ---------------------------------------------------
# Every geom is massless and collision-free (MASSLESS; contacts are disabled besides, and the
# compiler takes the inertia from the explicit <inertial> elements, never from geoms), so the
# visuals below change nothing in the dynamics. Visual assumptions, not spec values: the body
# is drawn as head, thorax and abdomen along the inclined long axis, taking these fractions
# of the body length from the nose back; the thorax is as wide as the body diameter, the head
# and the abdomen a little narrower; the abdomen is a body of revolution widest at 30 % of
# its length and tapering to the tip (a long slender body gives a long tapering abdomen, a
# short thick one a round abdomen). The wings are thin plates of the beta planform.
VISUAL_GROUP = 1        # the insect's visual geoms
WORLD_GROUP = 0         # the ground, a fixed world reference
HIDDEN_GROUP = 3        # the mass model's ellipsoid (not drawn by default)
MASSLESS = {"contype": 0, "conaffinity": 0, "mass": 0.0}
HEAD, THORAX, ABDOMEN = 0.15, 0.30, 0.55            # body-length fractions, nose to tail
HEAD_WIDTH, ABDOMEN_WIDTH = 0.85, 0.9               # body-diameter fractions
ABDOMEN_WIDEST = 0.3                                 # abdomen-length fraction
BODY_RGBA = {"head": [0.28, 0.18, 0.1, 1], "thorax": [0.36, 0.24, 0.13, 1],
             "abdomen": [0.55, 0.37, 0.18, 1], "eye": [0.35, 0.08, 0.05, 1]}
WING_RGBA = [0.78, 0.82, 0.88, 0.55]
CAMERA_FOVY_DEG = 45.0
GROUND = "ground"           # the ground plane's geom
GROUND_DEPTH = 2.0          # the ground's depth below the hover point, insect extents
GROUND_CLEARANCE = 1.0      # and at least this far below the insect's lowest point so far
# cameras following the insect (mode trackcom: they move with it, never turn), by name:
# (elevation above the horizontal, azimuth ahead of abeam on the insect's right side), deg.
# "track" nearly side on for the pitching motion, "portrait" higher and slightly behind
# abeam, where head, thorax, abdomen and both wings show.
CAMERAS = {"track": (20.0, 10.0), "portrait": (45.0, -15.0)}


INTEGRATORS = ("RK4", "Euler", "implicit", "implicitfast")   # MuJoCo's, by its names


def check_body(body: str) -> BodyJoints:
    """``body`` as a :data:`BodyJoints`: ``"planar"`` (x, z, pitch) or ``"free"`` (6 DoF);
    else :class:`~mjhover.core.errors.ParameterError` naming ``body`` and the allowed
    values."""
    if not isinstance(body, str) or body not in BODIES:
        raise ParameterError(f"body: {body!r} is not one of {', '.join(BODIES)}")
    return cast(BodyJoints, body)


def _quat_about_y(angle: float) -> np.ndarray:
    return np.array([np.cos(angle / 2), 0.0, np.sin(angle / 2), 0.0])


def build_mjcf(spec: InsectSpec, body: BodyJoints,
               integrator: str = "RK4") -> mjcf.RootElement:
    """The insect as an mjcf.RootElement (not yet compiled).

    ``integrator`` other than RK4 is for numerical checks only (see mjhover.physics.simulator).
    """
    body = check_body(body)
    if not isinstance(integrator, str) or integrator not in INTEGRATORS:
        raise ParameterError(f"integrator: {integrator!r} is not one of {', '.join(INTEGRATORS)}")
    root = mjcf.RootElement(model=f"{spec.name}_{body}")
    root.compiler.angle = "radian"
    root.compiler.inertiafromgeom = "false"
    root.compiler.autolimits = True
    insect = resolve(spec)
    root.option.timestep = insect.period_ms / spec.simulation.steps_per_wingbeat
    root.option.gravity = [0.0, 0.0, -spec.simulation.gravity_m_s2 * M_PER_S2_TO_MM_PER_MS2]
    root.option.integrator = integrator
    root.option.flag.contact = "disable"
    # MuJoCo would silently reset a blown-up state and carry on; let NaN show instead
    root.option.flag.autoreset = "disable"
    root.size.nuserdata = USERDATA_SIZE
    root.custom.add("numeric", name=MARKER, data=[MARKER_VERSION, 0])
    length = spec.body.length_mm
    _add_scene(root, spec)

    trunk = root.worldbody.add("body", name="body")
    if body == "planar":
        trunk.add("joint", name="x", type="slide", axis=[1, 0, 0])
        trunk.add("joint", name="z", type="slide", axis=[0, 0, 1])
        trunk.add("joint", name="pitch", type="hinge", axis=[0, -1, 0])
    else:
        trunk.add("freejoint", name="root")
    chi = np.radians(spec.kinematics.body_angle_deg)
    mass, principal = insect.body_mass_mg, insect.body_principal_inertia
    axis_quat = _quat_about_y(-chi)   # long axis (x) tilted nose-up by chi
    trunk.add("inertial", pos=[0, 0, 0], mass=mass, diaginertia=principal, quat=axis_quat)
    # the mass model's ellipsoid, hidden by default (geom group 3): what the inertia is of
    trunk.add("geom", name="body", type="ellipsoid", quat=axis_quat, group=HIDDEN_GROUP,
             size=[0.5 * length, 0.5 * spec.body.diameter_mm, 0.5 * spec.body.diameter_mm],
             rgba=[0.45, 0.3, 0.15, 0.5], **MASSLESS)
    _add_body_visuals(root, trunk, spec, axis_quat)
    for name, (elevation, ahead) in CAMERAS.items():
        target, offset = _camera_view(spec, elevation, ahead)
        cam_z = offset / np.linalg.norm(offset)
        cam_x = np.cross([0.0, 0.0, 1.0], cam_z)
        cam_x /= np.linalg.norm(cam_x)
        trunk.add("camera", name=name, mode="trackcom", pos=target + offset,
                 xyaxes=[*cam_x, *np.cross(cam_z, cam_x)], fovy=CAMERA_FOVY_DEG)

    strips = insect.planform
    beta = np.radians(spec.kinematics.stroke_plane_angle_deg)
    for side in SIDES:
        sign = SPAN_SIGN[side]
        wing = trunk.add("body", name=f"{side}_wing", pos=insect.wing_roots_mm[side],
                        quat=_quat_about_y(beta))
        for joint, axis in zip(WING_JOINTS, JOINT_AXES[side], strict=True):
            wing.add("joint", name=f"{side}_{joint}", type="hinge", axis=axis)
        inertia = insect.wing_inertia[side]
        tensor = inertia.inertia_mg_mm2
        wing.add("inertial", pos=inertia.centre_mm, mass=inertia.mass_mg,
                 fullinertia=[tensor[0, 0], tensor[1, 1], tensor[2, 2], tensor[0, 1],
                              tensor[0, 2], tensor[1, 2]])
        thickness = WING_THICKNESS_OVER_R * spec.wing.length_mm
        drawn = DRAWN_WINGS.get(spec.insect.species)
        if drawn is None:      # the aerodynamics' own planform
            plates = [(f"{side}_wing", wing_mesh(strips, sign, thickness), WING_RGBA, 0.0)]
        else:                  # a planform of its own, for the picture only
            plates = [(f"{side}_{part}", plate_mesh(*outline(spec.wing.length_mm), sign,
                                                          thickness), rgba, offset * thickness)
                      for part, (outline, rgba, offset) in drawn.items()]
        for name, (vertices, faces), rgba, z in plates:
            root.asset.add("mesh", name=name, vertex=vertices.ravel(), face=faces.ravel())
            place = {"pos": [0.0, 0.0, z]} if z else {}
            wing.add("geom", name=name, type="mesh", mesh=name, group=VISUAL_GROUP, rgba=rgba,
                     **place, **MASSLESS)
        for joint in WING_JOINTS:
            root.actuator.add("motor", name=f"{side}_{joint}", joint=f"{side}_{joint}",
                              gear=[1.0])
    if insect.inflow is not None:
        # the inflow state (docs/stateful-aero.md): an activation with first-order dynamics
        # and no force; the passive callback sets its control so that it follows Pitt-Peters'
        # momentum inflow
        root.actuator.add("general", name=INFLOW_ACTUATOR, joint=f"{SIDES[0]}_{WING_JOINTS[0]}",
                          gainprm=[0.0], biasprm=[0.0, 0.0, 0.0], dyntype="filter",
                          dynprm=[insect.inflow.time_constant_ms], ctrllimited=False,
                          actlimited=False)
    if insect.circulation is not None:
        # the Wagner lag's states (docs/stateful-aero.md section 7): per wing and term an
        # activation with first-order dynamics and no force; the passive callback sets its
        # control so that it follows Jones' rate on the reference section's clock
        for side in SIDES:
            for term, tau in zip(LAG_TERMS, insect.circulation.time_constants_ms, strict=True):
                root.actuator.add("general", name=lag_actuator(side, term),
                                  joint=f"{SIDES[0]}_{WING_JOINTS[0]}", gainprm=[0.0],
                                  biasprm=[0.0, 0.0, 0.0], dyntype="filter", dynprm=[tau],
                                  ctrllimited=False, actlimited=False)
    return root


def insect_size_mm(spec: InsectSpec) -> tuple[float, float]:
    """The insect's body length and wing span (mm; tip to tip, the wings spread across the
    body: twice the wing length plus the wing roots' separation)."""
    return spec.body.length_mm, 2 * spec.wing.length_mm + spec.body.wing_root_separation_mm


def insect_extent_mm(spec: InsectSpec) -> float:
    """The insect's largest dimension (mm): its body length or its wing span."""
    return max(insect_size_mm(spec))


def _camera_view(spec: InsectSpec, elevation_deg: float,
                 ahead_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Aim point (body frame, mm) and camera offset from it (mm) of a following camera: the
    point midway between the centre of mass and the wing roots, seen from above the right
    side, this close: the insect's extent (wing span) 85 % as wide as the frame is high."""
    target = 0.5 * resolve(spec).wing_roots_mm["left"] * np.array([1.0, 0.0, 1.0])
    elevation, ahead = np.radians(elevation_deg), np.radians(ahead_deg)
    distance = insect_extent_mm(spec) / (2 * 0.85 * np.tan(np.radians(CAMERA_FOVY_DEG) / 2))
    direction = np.array([np.cos(elevation) * np.sin(ahead), -np.cos(elevation) * np.cos(ahead),
                          np.sin(elevation)])
    return target, distance * direction


def _add_scene(root: mjcf.RootElement, spec: InsectSpec) -> None:
    """Sky, light and a ground grid well below the insect (a fixed world reference that the
    tracking camera sees move as the body moves; the renderer and the viewer lower it with
    a falling insect, :func:`ground_height_mm`). Shadows stay off."""
    extent = insect_extent_mm(spec)
    root.visual.map.znear = 0.01
    root.visual.map.zfar = 1000
    root.visual.quality.shadowsize = 0
    root.visual.headlight.ambient = [0.35, 0.35, 0.35]
    root.visual.headlight.diffuse = [0.5, 0.5, 0.5]
    root.visual.rgba.haze = [0.85, 0.9, 0.95, 1]
    root.statistic.extent = extent
    root.asset.add("texture", name="sky", type="skybox", builtin="gradient",
                   rgb1=[0.55, 0.7, 0.9], rgb2=[0.95, 0.97, 1.0], width=256, height=256)
    root.asset.add("texture", name="grid", type="2d", builtin="checker", width=512, height=512,
                   rgb1=[0.66, 0.71, 0.62], rgb2=[0.62, 0.68, 0.58], mark="edge",
                   markrgb=[0.42, 0.48, 0.4])
    cell = extent                       # one checker square of the ground (mm)
    half = 60 * extent
    root.asset.add("material", name="grid", texture="grid", texrepeat=[half / cell] * 2,
                   texuniform=False, reflectance=0.0)
    root.worldbody.add("light", name="sun", directional=True, pos=[0, 0, 10 * extent],
                       dir=[0.3, 0.4, -1], castshadow=False, diffuse=[0.6, 0.6, 0.6])
    root.worldbody.add("geom", name=GROUND, type="plane", pos=[0, 0, -GROUND_DEPTH * extent],
                       size=[half, half, 0.1 * extent], material="grid", group=WORLD_GROUP,
                       **MASSLESS)


def ground_height_mm(extent: float, lowest_mm: float) -> float:
    """Where the ground is drawn (world z, mm): GROUND_DEPTH insect extents below the hover
    point, lowered with an insect that falls so that it stays GROUND_CLEARANCE extents below
    the lowest height ``lowest_mm`` its centre of mass has reached (the ground never comes
    back up: a falling insect never passes through it, and a climb shows against it)."""
    return min(-GROUND_DEPTH * extent, lowest_mm - GROUND_CLEARANCE * extent)


def _add_body_visuals(root: mjcf.RootElement, body, spec: InsectSpec,
                      axis_quat: np.ndarray) -> None:
    """Head (with compound eyes), thorax and abdomen along the inclined long axis."""
    length, diameter = spec.body.length_mm, spec.body.diameter_mm
    chi = np.radians(spec.kinematics.body_angle_deg)
    axis = np.array([np.cos(chi), 0.0, np.sin(chi)])
    up = np.array([-np.sin(chi), 0.0, np.cos(chi)])      # the body's dorsal direction
    nose = 0.5 * length
    head_c = nose - 0.5 * HEAD * length
    thorax_c = nose - (HEAD + 0.5 * THORAX) * length
    abdomen_front = nose - (HEAD + THORAX) * length
    r_head = 0.5 * HEAD_WIDTH * diameter
    head_size = [0.5 * HEAD * length, r_head, 0.9 * r_head]
    body.add("geom", name="head", type="ellipsoid", pos=head_c * axis, quat=axis_quat,
             size=head_size, group=VISUAL_GROUP, rgba=BODY_RGBA["head"], **MASSLESS)
    for side in SIDES:
        lateral = np.array([0.0, SPAN_SIGN[side] * 0.55 * r_head, 0.0])
        body.add("geom", name=f"{side}_eye", type="ellipsoid",
                 pos=(head_c + 0.15 * head_size[0]) * axis + 0.15 * r_head * up + lateral,
                 quat=axis_quat, size=[0.75 * head_size[0], 0.5 * r_head, 0.7 * r_head],
                 group=VISUAL_GROUP, rgba=BODY_RGBA["eye"], **MASSLESS)
    # the thorax a little longer than its share, so that it overlaps head and abdomen
    body.add("geom", name="thorax", type="ellipsoid", pos=thorax_c * axis, quat=axis_quat,
             size=[0.6 * THORAX * length, 0.5 * diameter, 0.5 * diameter],
             group=VISUAL_GROUP, rgba=BODY_RGBA["thorax"], **MASSLESS)
    vertices, faces = abdomen_mesh(ABDOMEN * length, 0.5 * ABDOMEN_WIDTH * diameter)
    root.asset.add("mesh", name="abdomen", vertex=vertices.ravel(), face=faces.ravel())
    # the mesh runs along -x from its front end (the waist), here slightly inside the thorax
    body.add("geom", name="abdomen", type="mesh", mesh="abdomen",
             pos=(abdomen_front + 0.03 * length) * axis, quat=axis_quat,
             group=VISUAL_GROUP, rgba=BODY_RGBA["abdomen"], **MASSLESS)


def abdomen_mesh(length: float, radius: float, n_stations: int = 24,
                 n_around: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """A closed body of revolution along -x from x = 0 (the waist) to x = -length: vertices
    (n, 3) and outward-oriented triangles (m, 3). Widest (``radius``) at ABDOMEN_WIDEST of its
    length; elliptical towards the waist (which keeps 70 % of the width) and tapering to a
    point at the tip."""
    u = np.linspace(0.0, 1.0, n_stations + 2)[1:-1]
    ahead = np.clip((ABDOMEN_WIDEST - u) / ABDOMEN_WIDEST, 0.0, 1.0)
    behind = np.clip((u - ABDOMEN_WIDEST) / (1 - ABDOMEN_WIDEST), 0.0, 1.0)
    front = np.sqrt(1 - (1 - 0.7**2) * ahead**2)
    back = (1 - behind**2) ** 0.75
    r = radius * np.where(u < ABDOMEN_WIDEST, front, back)
    theta = 2 * np.pi * np.arange(n_around) / n_around
    # x decreasing along the stations: order each ring clockwise about +x so faces face out
    rings = np.stack([np.broadcast_to(-length * u[:, None], (n_stations, n_around)),
                      r[:, None] * np.cos(-theta), r[:, None] * np.sin(-theta)], axis=-1)
    vertices = np.vstack([rings.reshape(-1, 3), [[0.0, 0.0, 0.0], [-length, 0.0, 0.0]]])
    waist, tip = len(vertices) - 2, len(vertices) - 1
    faces = []
    for i in range(n_stations - 1):
        for j in range(n_around):
            a, b = i * n_around + j, i * n_around + (j + 1) % n_around
            c, d = b + n_around, a + n_around
            faces += [(a, b, c), (a, c, d)]
    last = (n_stations - 1) * n_around
    for j in range(n_around):
        k = (j + 1) % n_around
        faces += [(waist, k, j), (tip, last + j, last + k)]
    return vertices, np.array(faces)


def wing_mesh(strips: Planform, span_sign: int, thickness: float,
              n_intervals: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """A closed thin plate of the wing's beta planform in the wing frame (pitch axis on y):
    vertices (n, 3) and outward-oriented triangles (m, 3) (:func:`plate_mesh`)."""
    return plate_mesh(*strips.outline(n_intervals), span_sign, thickness,
                      sliver=0.01 * strips.area_mm2 / strips.length_mm)


def plate_mesh(r: np.ndarray, x_le: np.ndarray, x_te: np.ndarray, span_sign: int,
               thickness: float, sliver: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A closed thin plate of an outline in the wing frame: leading- and trailing-edge x (mm)
    at spanwise stations r (mm, root to tip); vertices (n, 3) and outward-oriented triangles
    (m, 3). Rows of four vertices per station: upper leading edge, upper trailing edge, lower
    leading, lower trailing. Stations of zero chord keep a ``sliver`` of chord (default 1 % of
    the mean chord) to stay non-degenerate."""
    if sliver is None:
        sliver = 0.01 * float(np.trapezoid(x_le - x_te, r)) / (r[-1] - r[0])
    mid = 0.5 * (x_le + x_te)
    x_le, x_te = np.maximum(x_le, mid + 0.5 * sliver), np.minimum(x_te, mid - 0.5 * sliver)
    h = 0.5 * thickness
    y = span_sign * r
    rows = [[(le, yy, h), (te, yy, h), (le, yy, -h), (te, yy, -h)]
            for le, te, yy in zip(x_le, x_te, y, strict=True)]
    vertices = np.array(rows).reshape(-1, 3)
    faces = []
    for k in range(len(r) - 1):
        tl, tt, bl, bt = 4 * k, 4 * k + 1, 4 * k + 2, 4 * k + 3
        tl2, tt2, bl2, bt2 = tl + 4, tt + 4, bl + 4, bt + 4
        faces += [(tl, tl2, tt), (tl2, tt2, tt),          # upper surface (+z)
                  (bl, bt, bl2), (bl2, bt, bt2),          # lower surface (-z)
                  (tl, bl, bl2), (tl, bl2, tl2),          # leading edge (+x)
                  (tt, bt2, bt), (tt, tt2, bt2)]          # trailing edge (-x)
    n = 4 * (len(r) - 1)
    faces += [(0, 1, 3), (0, 3, 2),                       # root end (-y)
              (n, n + 3, n + 1), (n, n + 2, n + 3)]       # tip end (+y)
    faces = np.array(faces)
    if span_sign < 0:            # mirrored in y: reverse the triangles to keep them outward
        faces = faces[:, ::-1]
    return vertices, faces


def _stations(extent: float, n: int = 48) -> np.ndarray:
    """Fractions 0..extent, cosine-spaced (finer at root and tip)."""
    return extent * 0.5 * (1.0 - np.cos(np.pi * np.arange(n + 1) / n))


def hawkmoth_forewing(length: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The drawn forewing of a hawkmoth (visual only), wing length ``length`` (mm): long
    and narrow, its leading edge swept back (the tip 0.16 R behind the root's leading edge),
    widening from 0.22 R at the root to 0.27 R at 65 % of the span and closing in a convex
    outer margin to a pointed apex; the pitch axis a quarter chord behind the leading edge
    at the root. Radius, leading- and trailing-edge x (mm, wing frame)."""
    s = _stations(1.0)
    chord = np.where(s <= 0.65, 0.22 + 0.08 * s / 0.65,
                     0.30 * np.clip(1 - (s - 0.65) / 0.35, 0.0, 1.0) ** 0.6)
    x_le = 0.25 * 0.22 - 0.16 * s**2
    return s * length, x_le * length, (x_le - chord) * length


def hawkmoth_hindwing(length: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The drawn hindwing of a hawkmoth (visual only): a rounded lobe of 0.5 R behind the
    forewing, whose root it shares (a moth's wings are coupled and beat as one)."""
    s = _stations(0.5)
    lobe = np.sqrt(np.clip(1 - (s / 0.5) ** 2, 0.0, 1.0))
    x_le = -0.02 - 0.14 * s
    chord = 0.12 + 0.18 * lobe - 0.12 * (s / 0.5) ** 2
    return s * length, x_le * length, (x_le - np.maximum(chord, 0.0)) * length


# drawn wings that are not the aerodynamics' planform, by species: part -> (outline, colour,
# z offset in plate thicknesses: the hindwing just under the forewing)
DRAWN_WINGS = {
    "Manduca sexta": {"forewing": (hawkmoth_forewing, [0.42, 0.38, 0.34, 0.95], 0.0),
                      "hindwing": (hawkmoth_hindwing, [0.5, 0.38, 0.28, 0.95], -1.5)},
}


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


_XML_CACHE: OrderedDict[tuple, str] = OrderedDict()
_XML_CACHE_SIZE = 16
_XML_LOCK = threading.Lock()


#: significant digits of the MJCF text's numbers (dm_control's ``%.12g``)
XML_PRECISION = 12
#: the mesh attributes written by :func:`mjcf_text` itself
MESH_ARRAYS = ("vertex", "face")


@functools.lru_cache(maxsize=64)
def _array_text(dtype: str, raw: bytes) -> str:
    """One mesh array as dm_control writes it (kept: the meshes of nearby specs agree)."""
    fmt = f"%.{XML_PRECISION}g"
    return " ".join(fmt % v for v in np.frombuffer(raw, dtype=dtype))


def mjcf_text(root) -> str:
    """``root.to_xml_string(precision=12)``, character for character, with the meshes'
    vertex and face arrays (most of the numbers) formatted here in one pass rather than by
    dm_control's one ``np.savetxt`` row per number: each number ``%.12g``, separated by
    single spaces, as ``savetxt`` writes a one-dimensional array. ``root`` is left with the
    placeholders; a test checks the text equals dm_control's."""
    fmt = f"%.{XML_PRECISION}g"
    texts = {}
    for mesh in root.asset.find_all("mesh"):
        for attr in MESH_ARRAYS:
            values = getattr(mesh, attr)
            if values is None:
                continue
            marker = 900000000001 + len(texts)   # a number no model holds, "%.12g" exact
            texts[f'"{fmt % marker}"'] = f'"{_array_text(values.dtype.str, values.tobytes())}"'
            setattr(mesh, attr, [marker])
    text = root.to_xml_string(precision=XML_PRECISION)
    for marker, values in texts.items():
        if text.count(marker) != 1:
            raise RuntimeError(f"mjcf_text: the placeholder {marker} is not unique")
        text = text.replace(marker, values)
    return text


def model_xml(spec: InsectSpec, body: BodyJoints, integrator: str = "RK4") -> str:
    """MJCF text of the insect, loadable with ``mujoco.MjModel.from_xml_string``.

    The text does not depend on the aerodynamics (``spec.aero`` lives in the handler) but
    for ``aero.inflow`` and ``aero.circulation``, which add the air-load states' actuators,
    so the last few texts are
    kept by everything else: the derivative budget's variants, which differ in their
    aerodynamics only, share one (a test checks the independence).
    """
    key = (spec.insect, spec.body, spec.wing, spec.kinematics, spec.simulation,
           spec.aero.inflow, spec.aero.circulation, body, integrator)
    with _XML_LOCK:
        if key in _XML_CACHE:
            _XML_CACHE.move_to_end(key)
            return _XML_CACHE[key]
    text = mjcf_text(build_mjcf(spec, body, integrator))
    with _XML_LOCK:
        _XML_CACHE[key] = text
        while len(_XML_CACHE) > _XML_CACHE_SIZE:
            _XML_CACHE.popitem(last=False)
    return text


def asset_path(name: str, body: BodyJoints, directory: Path | None = None) -> Path:
    """Path of a built-in insect's MJCF file: the package data (``assets/`` in a checkout).

    ``name`` is the built-in's name (one of ``BUILTIN_INSECTS``), never a spec's
    ``insect.name``: a renamed or modified insect has no file of its own (its model is built
    from its spec, :func:`model_xml`); ParameterError for any other name.
    """
    if name not in BUILTIN_INSECTS:
        raise ParameterError(f"name: {name!r} is not a built-in insect; allowed "
                             f"{', '.join(BUILTIN_INSECTS)} (a spec's model is built from the "
                             "spec, model_xml, and has no file)")
    directory = directory or assets_folder()
    suffix = "" if body == "free" else f"_{body}"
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
