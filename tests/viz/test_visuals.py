"""What the models look like: visual geometry that carries no mass and no collision, closed
meshes of the planform and the body, frames that show the insect, overlays, videos that show
the flapping, and the gallery command."""

from __future__ import annotations

import os
import sys
from collections import Counter

import imageio.v2 as imageio
import mujoco
import numpy as np
import pytest

from mjhover.analysis.orbit import hover_cycle
from mjhover.cli import main
from mjhover.insect.model import (
    DRAWN_WINGS,
    GROUND,
    HIDDEN_GROUP,
    VISUAL_GROUP,
    WORLD_GROUP,
    abdomen_mesh,
    build_mjcf,
    insect_extent_mm,
    insect_size_mm,
    model_xml,
    plate_mesh,
    wing_mesh,
)
from mjhover.insect.planform import WING_THICKNESS_OVER_R, wing_inertia, wing_planform
from mjhover.insect.resolved import body_inertia
from mjhover.physics.callbacks import REGISTRY
from mjhover.physics.simulator import Simulator
from mjhover.spec import BUILTIN_INSECTS, load_spec
from mjhover.viz.render import (
    OffscreenRenderer,
    StepFilm,
    overlay_text,
    render_still,
    scale_bar_mm,
    slow_motion,
)

CASES = [(n, j) for n in BUILTIN_INSECTS for j in ("free", "planar")]
MASS_FIELDS = ("body_mass", "body_inertia", "body_ipos", "body_iquat", "body_subtreemass",
               "body_pos", "body_quat", "jnt_axis", "jnt_pos", "dof_armature", "dof_damping")


def quat_matrix(quat: np.ndarray) -> np.ndarray:
    out = np.empty(9)
    mujoco.mju_quat2Mat(out, quat)
    return out.reshape(3, 3)


@pytest.mark.parametrize(("name", "joints"), CASES)
def test_visual_geoms_carry_no_mass_and_no_collision(name, joints):
    spec = load_spec(name)
    m = mujoco.MjModel.from_xml_string(model_xml(spec, joints))
    assert np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0)
    groups = Counter(int(g) for g in m.geom_group)
    assert groups[WORLD_GROUP] == 1 and groups[HIDDEN_GROUP] == 1      # ground, mass ellipsoid
    assert groups[VISUAL_GROUP] == m.ngeom - 2
    # body and wings: exactly the spec's mass model, from the explicit <inertial> elements
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "body")
    mass, principal = body_inertia(spec)
    assert m.body_mass[body] == pytest.approx(mass, rel=1e-12)
    chi = np.radians(spec.kinematics.body_angle_deg)
    axis = quat_matrix(np.array([np.cos(-chi / 2), 0.0, np.sin(-chi / 2), 0.0]))
    expected = axis @ np.diag(principal) @ axis.T
    rot = quat_matrix(m.body_iquat[body])
    got = rot @ np.diag(m.body_inertia[body]) @ rot.T
    assert np.allclose(got, expected, rtol=0, atol=1e-9 * principal.max())
    strips = wing_planform(spec)
    for side, sign in (("left", 1), ("right", -1)):
        wing = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{side}_wing")
        w = wing_inertia(spec, strips, sign)
        assert m.body_mass[wing] == pytest.approx(w.mass_mg, rel=1e-12)
        assert np.allclose(m.body_ipos[wing], w.centre_mm, rtol=0, atol=1e-11 * spec.wing.length_mm)
        rot = quat_matrix(m.body_iquat[wing])
        got = rot @ np.diag(m.body_inertia[wing]) @ rot.T
        scale = np.abs(w.inertia_mg_mm2).max()
        assert np.allclose(got, w.inertia_mg_mm2, rtol=0, atol=1e-9 * scale)
    # and bitwise what the same model compiles to with every geom and mesh taken away
    bare = build_mjcf(spec, joints)
    for element in bare.find_all("geom") + bare.find_all("mesh"):
        element.remove()
    b = mujoco.MjModel.from_xml_string(bare.to_xml_string(precision=12))
    for field in MASS_FIELDS:
        assert np.array_equal(getattr(m, field), getattr(b, field)), field
    assert m.opt.timestep == b.opt.timestep and np.array_equal(m.opt.gravity, b.opt.gravity)


def edge_counts(faces: np.ndarray) -> Counter:
    return Counter(tuple(sorted(e)) for f in faces for e in ((f[0], f[1]), (f[1], f[2]),
                                                              (f[2], f[0])))


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6)


@pytest.mark.parametrize("name", BUILTIN_INSECTS)
def test_wing_meshes_are_closed_plates_of_the_planform(name):
    spec = load_spec(name)
    strips = wing_planform(spec)
    thickness = WING_THICKNESS_OVER_R * spec.wing.length_mm
    for sign in (1, -1):
        vertices, faces = wing_mesh(strips, sign, thickness)
        assert set(edge_counts(faces).values()) == {2}           # closed: each edge twice
        volume = signed_volume(vertices, faces)                  # outward: positive
        assert volume == pytest.approx(strips.area_mm2 * thickness, rel=2e-3)
        assert np.all(sign * vertices[:, 1] >= 0)                # on its own side
        assert vertices[:, 1].max() - vertices[:, 1].min() == pytest.approx(
            spec.wing.length_mm)
    r, x_le, x_te = strips.outline(400)
    assert np.trapezoid(x_le - x_te, r) == pytest.approx(strips.area_mm2, rel=1e-4)
    assert np.allclose(x_le, spec.wing.pitch_axis_chord * (x_le - x_te))


def test_abdomen_mesh_is_closed_and_outward():
    vertices, faces = abdomen_mesh(10.0, 2.0)
    assert set(edge_counts(faces).values()) == {2}
    assert 0.5 * np.pi * 4 * 10 < signed_volume(vertices, faces) < np.pi * 4 * 10
    assert vertices[:, 0].min() == -10.0 and vertices[:, 0].max() == 0.0


def hover_sim(name: str) -> Simulator:
    spec = load_spec(name)
    sim = Simulator(spec, "free")
    hover = hover_cycle(spec, "free", sim.backend)
    sim.set_kinematics(hover.kinematics)
    sim.reset(dict(hover.state))
    return sim


@pytest.mark.parametrize("name", BUILTIN_INSECTS)
def test_the_tracking_camera_frames_the_insect_over_a_wingbeat(name):
    """Insect pixels (those that change when the insect's geoms are hidden) cover a good part
    of the frame, centred, and stay inside it through the wingbeat; the body's browns show."""
    sim = hover_sim(name)
    size = 160
    with OffscreenRenderer(sim.model, size, size) as renderer:
        centres, extents = [], []
        for _ in range(4):
            renderer.option.geomgroup[VISUAL_GROUP] = 1
            renderer.update_scene(sim.data, "track")
            frame = renderer.render().astype(int)
            renderer.option.geomgroup[VISUAL_GROUP] = 0
            renderer.update_scene(sim.data, "track")
            background = renderer.render().astype(int)
            insect = np.abs(frame - background).sum(axis=2) > 30
            rows, cols = np.nonzero(insect)
            assert 0.02 < insect.mean() < 0.6
            centres.append([rows.mean() / size, cols.mean() / size])
            extents.append(max(np.ptp(rows), np.ptp(cols)) / size)
            assert np.all(np.abs(np.array(centres[-1]) - 0.5) < 0.2)
            assert not (insect[0].any() or insect[-1].any())   # nothing cut at top or bottom
            centre = frame[size // 3: 2 * size // 3, size // 3: 2 * size // 3]
            assert ((centre[..., 0] > centre[..., 2] + 40) & insect[
                size // 3: 2 * size // 3, size // 3: 2 * size // 3]).sum() > 20   # brown
            with REGISTRY.installed():
                mujoco.mj_step(sim.model, sim.data, nstep=sim.steps_per_wingbeat // 4)
    sim.close()
    assert np.all(np.abs(np.mean(centres, axis=0) - 0.5) < 0.1)   # centred over the wingbeat
    assert min(extents) > 0.25 and max(extents) > 0.45               # filling a good part


def test_the_overlay_states_time_wingbeat_and_slow_motion():
    labels, values = overlay_text(18.3, 6.1, slow_motion(6.1, 10, 25))
    assert labels.splitlines() == ["time", "wingbeat", "slow motion"]
    assert values.splitlines() == ["18.30 ms", "4 (phase 0.00)", "65.6x"]
    assert slow_motion(1000.0, 25, 25) == 1.0          # 1 s wingbeats, 25 frames each: real time
    spec = load_spec("fruitfly")
    labels, values = overlay_text(0.0, 6.1, None, spec, ("closed loop", "periodic LQR"))
    assert labels.splitlines() == ["closed loop", "time", "wingbeat", "size"]
    length, span = insect_size_mm(spec)
    assert values.splitlines()[-1] == f"body {length:.3g} mm, wing span {span:.3g} mm"
    assert length == spec.body.length_mm and span > 2 * spec.wing.length_mm
    sim = hover_sim("dronefly")
    with OffscreenRenderer(sim.model, 240, 320) as renderer:
        renderer.update_scene(sim.data, "track")
        plain = renderer.render().astype(int)
        marked = renderer.render(overlay_text(0.0, sim.period, 65.6)).astype(int)
    sim.close()
    corner = np.abs(marked - plain)[:60, :120].sum(axis=2) > 60
    assert corner.mean() > 0.05 and np.array_equal(marked[160:], plain[160:])


def mean_frame_difference(path) -> float:
    frames = np.asarray(imageio.mimread(path), dtype=float).mean(axis=3)   # grey levels
    return float(np.abs(np.diff(frames, axis=0)).mean())


def test_the_lqr_video_shows_the_flapping(tmp_path, capsys):
    """Open loop beside closed loop, two labelled panels; several frames inside each
    wingbeat: the wings move from frame to frame in both (one frame per wingbeat at the same
    phase gave a mean frame difference of 0.013 grey levels)."""
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "envs"))
    import lqr_hover

    out = tmp_path / "lqr.mp4"
    lqr_hover.main(["--insect", "hawkmoth", "--wingbeats", "3", "--video", str(out)])
    assert "slow motion" in capsys.readouterr().out
    frames = np.asarray(imageio.mimread(out))
    assert frames.shape[:3] == (3 * 8, 480, 2 * 480)     # two panels side by side
    assert mean_frame_difference(out) > 1.0
    left, right = frames[..., :470, :].astype(int), frames[..., 490:, :].astype(int)
    for panel in (left, right):                          # both flap
        assert np.abs(np.diff(panel.mean(axis=3), axis=0)).mean() > 1.0
    # each panel labelled: the overlay's first line (open loop / closed loop) differs
    titles = np.abs(left[0, :18, :100] - right[0, :18, :100]).sum(axis=2) > 60
    assert titles.any()


REFINED_DRONEFLY = {"simulation.flip_substeps": 4, "simulation.flip_window_wingbeats": 0.04}


@pytest.mark.parametrize("overrides", [None, REFINED_DRONEFLY])
def test_filming_leaves_the_environment_alone(overrides):
    """The film replays each step on a scratch copy: the environment's flight is bitwise the
    one it flies unfilmed (on a refined step grid too, replayed by its simulator)."""
    import gymnasium as gym

    import mjhover  # noqa: F401

    states = []
    for filmed in (False, True):
        env = gym.make("mjhover/DroneflyHoverPlanar-v0", spec_overrides=overrides)
        env.reset(seed=3)
        base = env.unwrapped
        film = StepFilm(base.model, base.period, 5, width=64, height=64,
                        simulator=base.sim if overrides else None) if filmed else None
        for k in range(3):
            if film:
                film.before(base.data)
            env.step(np.full(env.action_space.shape, 0.2 * k))
            if film:
                film.after(base.data, base.frame_skip)
        states.append(np.concatenate([base.data.qpos, base.data.qvel, [base.data.time]]))
        if film:
            assert len(film.frames) == film.n_frames == 15
            film.close()
        env.close()
    assert np.array_equal(*states)


def test_a_refined_step_replayed_as_uniform_steps_is_refused():
    """A film told nothing of a refined grid replays uniform steps, which do not end on the
    flight's state: it says so instead of filming another flight."""
    import gymnasium as gym

    import mjhover  # noqa: F401

    env = gym.make("mjhover/DroneflyHoverPlanar-v0", spec_overrides=REFINED_DRONEFLY)
    env.reset(seed=3)
    base = env.unwrapped
    with StepFilm(base.model, base.period, 2, width=32, height=32) as film:
        film.before(base.data)
        env.step(np.zeros(env.action_space.shape))
        with pytest.raises(RuntimeError, match="did not end on the simulation's state"):
            film.after(base.data, base.frame_skip)
    env.close()


SHIPPED_GALLERY = os.path.join(os.path.dirname(__file__), "..", "..", "docs", "gallery")


def test_the_gallery_command_writes_its_pictures_and_the_shipped_ones_are_current(tmp_path,
                                                                                  capsys):
    """The gallery's pictures, and its record of what they show (model, state, overlay,
    exponents): the shipped record is today's (a stale picture, such as the hawkmoth drawn
    before it went to 400 steps per wingbeat, is found on any machine); the shipped pictures
    look like fresh ones (another machine's GL may shade edge pixels differently: a loose
    pixel tolerance, the record being the exact check)."""
    import json

    assert main(["gallery", "--out", str(tmp_path)]) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted([f"{name}.png" for name in BUILTIN_INSECTS]
                           + ["hawkmoth_exponents.png", "gallery.json"])
    for path in tmp_path.glob("*.png"):
        assert 10_000 < path.stat().st_size < 300_000
        image = imageio.imread(path)
        assert image.ndim == 3 and image.std() > 10
        shipped = imageio.imread(os.path.join(SHIPPED_GALLERY, path.name))
        assert shipped.shape == image.shape, path.name
        assert np.abs(shipped.astype(float) - image).mean() < 1.0, path.name
    assert capsys.readouterr().out.count("wrote ") == len(BUILTIN_INSECTS) + 2
    fresh = json.loads((tmp_path / "gallery.json").read_text())
    with open(os.path.join(SHIPPED_GALLERY, "gallery.json")) as f:
        shipped = json.load(f)
    assert shipped["stills"].keys() == fresh["stills"].keys()
    for name, record in fresh["stills"].items():
        old = shipped["stills"][name]
        assert old["model_sha256"] == record["model_sha256"], f"{name}: regenerate the gallery"
        assert old["overlay"] == record["overlay"], name
        assert np.allclose(old["qpos"], record["qpos"], rtol=1e-6, atol=1e-9), name
    for key in ("floquet", "averaged"):
        assert np.allclose([[e["re"], e["im"]] for e in shipped["exponents"][key]],
                           [[e["re"], e["im"]] for e in fresh["exponents"][key]],
                           rtol=1e-6, atol=1e-9), key


HEADLESS = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}


@pytest.mark.parametrize("backend", ["osmesa", "glfw"])
@pytest.mark.parametrize("command", [["gallery", "--out", "{tmp}/gallery"],
                                     ["render", "dronefly", "--cycles", "0.2",
                                      "--out", "{tmp}/hover.mp4"]])
def test_an_opengl_backend_that_cannot_start_here_is_one_line(tmp_path, backend, command):
    """MUJOCO_GL naming a backend that cannot make a context on a headless machine (GLFW
    without a display; OSMesa where libOSMesa is missing): one line, exit 2, nothing written
    (where OSMesa is installed the command simply works)."""
    import subprocess

    argv = [a.format(tmp=tmp_path) for a in command]
    proc = subprocess.run([sys.executable, "-m", "mjhover.cli", *argv], capture_output=True,
                          text=True, timeout=300, env={**HEADLESS, "MUJOCO_GL": backend})
    if proc.returncode == 0 and backend == "osmesa":
        return                                    # OSMesa is installed here: it rendered
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"mjhover: error: MUJOCO_GL: '{backend}' cannot make an "
                               "OpenGL context here: ")
    assert "MUJOCO_GL=egl" in lines[0]
    assert list(tmp_path.iterdir()) == []


def test_the_scale_bar_is_a_round_length_at_the_insect():
    """The bar (bottom left) is as long, in pixels, as a rod of its length drawn in the scene
    across the view at the insect's centre of mass; a round length; shorter for a smaller
    insect (the four are framed alike: the bar tells their sizes apart)."""
    assert [scale_bar_mm(x) for x in (0.7, 1.0, 3.9, 4.99, 17.0, 130.0)] == [0.5, 1, 2, 2, 10,
                                                                              100]
    bars = {}
    for name in ("fruitfly", "bumblebee", "hawkmoth"):
        sim = hover_sim(name)
        width, height = 400, 300
        with OffscreenRenderer(sim.model, height, width) as renderer:
            renderer.update_scene(sim.data, "portrait")
            frame = renderer.render().astype(int)
            length = scale_bar_mm(0.3 * width / renderer.px_per_mm)
            # the bar: the longest run of near-black pixels in a row of the bottom left
            dark = (frame[height - 80:, : width // 2] < 40).all(axis=2)
            bar_px = dark.sum(axis=1).max()
            # a thin rod of that length across the view at the centre of mass, alone
            renderer.option.geomgroup[:] = 0
            renderer.update_scene(sim.data, "portrait")
            body = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, "body")
            cam = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_CAMERA, "portrait")
            right = sim.data.cam_xmat[cam].reshape(3, 3)[:, 0]
            centre = sim.data.subtree_com[body]
            scene = renderer._scene
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_CYLINDER, np.zeros(3), np.zeros(3),
                                np.zeros(9), np.array([1, 0, 0, 1], dtype=np.float32))
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CYLINDER, 0.01 * length,
                                 centre - 0.5 * length * right, centre + 0.5 * length * right)
            scene.ngeom += 1
            rod = renderer.render(scale_bar=False).astype(int)
        sim.close()
        red = (rod[..., 0] > 150) & (rod[..., 1] < 80)
        cols = np.nonzero(red.any(axis=0))[0]
        assert abs(bar_px - (cols.max() - cols.min() + 1)) <= 3, (name, bar_px, cols)
        assert 0.12 * width <= bar_px <= 0.3 * width + 1
        mantissa = length / 10 ** np.floor(np.log10(length))
        assert min(abs(mantissa - m) for m in (1, 2, 5)) < 1e-9
        bars[name] = length
    assert bars["fruitfly"] < bars["bumblebee"] < bars["hawkmoth"]


def test_the_hawkmoth_has_narrow_swept_forewings_of_its_own():
    """Visual only: the hawkmoth is drawn with a forewing and a hindwing of their own (closed
    plates), the forewing narrower than the aerodynamics' planform and swept back; the
    other insects keep the beta planform; the mass model is untouched (the test above)."""
    spec = load_spec("hawkmoth")
    R = spec.wing.length_mm
    r, x_le, x_te = DRAWN_WINGS[spec.insect.species]["forewing"][0](R)
    area = np.trapezoid(x_le - x_te, r)
    assert r[-1] == pytest.approx(R)
    assert R**2 / area > 1.5 * R / spec.wing.mean_chord_mm   # aspect ratio: narrower
    assert x_le[0] - x_le[-1] > 0.1 * R                       # the tip swept back
    for part in ("forewing", "hindwing"):
        vertices, faces = plate_mesh(*DRAWN_WINGS[spec.insect.species][part][0](R), 1,
                                     WING_THICKNESS_OVER_R * R)
        assert set(edge_counts(faces).values()) == {2} and signed_volume(vertices, faces) > 0
    m = mujoco.MjModel.from_xml_string(model_xml(spec, "free"))
    names = {m.geom(i).name for i in range(m.ngeom)}
    assert {"left_forewing", "left_hindwing", "right_forewing", "right_hindwing"} <= names
    assert "left_wing" not in names
    other = mujoco.MjModel.from_xml_string(model_xml(load_spec("dronefly"), "free"))
    assert "left_wing" in {other.geom(i).name for i in range(other.ngeom)}


def test_a_falling_insect_never_passes_through_the_ground():
    """The ground is drawn below the lowest point the insect has reached: an insect put far
    below the hover point is seen whole, as at hover, with the ground under it."""
    sim = hover_sim("dronefly")
    extent = insect_extent_mm(sim.spec)
    size = 160
    counts = []
    with OffscreenRenderer(sim.model, size, size) as renderer:
        for drop in (0.0, 2.3, 7.0):        # in extents; the ground starts 2 below hover
            sim.data.qpos[2] = -drop * extent
            mujoco.mj_forward(sim.model, sim.data)
            renderer.option.geomgroup[VISUAL_GROUP] = 1
            renderer.update_scene(sim.data, "track")
            frame = renderer.render(scale_bar=False).astype(int)
            renderer.option.geomgroup[VISUAL_GROUP] = 0
            renderer.update_scene(sim.data, "track")
            background = renderer.render(scale_bar=False).astype(int)
            counts.append((np.abs(frame - background).sum(axis=2) > 30).sum())
            ground = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, GROUND)
            scene = renderer._scene
            z = [scene.geoms[i].pos[2] for i in range(scene.ngeom)
                 if scene.geoms[i].objid == ground
                 and scene.geoms[i].objtype == mujoco.mjtObj.mjOBJ_GEOM]
            body = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, "body")
            assert z and z[0] <= sim.data.subtree_com[body][2] - extent + 1e-4 * extent
            assert ((background[..., 1] > background[..., 2]).mean() > 0.2)   # ground in view
        renderer.reset_ground()
    sim.close()
    assert min(counts) > 0.8 * max(counts), counts


def test_rendering_is_deterministic(tmp_path):
    """Same machine, same bytes: a still rendered twice in one process and once in another
    is the same PNG (no clock, thread or GL state enters a frame)."""
    import subprocess

    spec = load_spec("fruitfly")
    paths = [render_still(spec, tmp_path / f"{k}.png") for k in range(2)]
    code = ("import sys; from mjhover.spec import load_spec; from mjhover.viz.render import "
            "render_still; render_still(load_spec('fruitfly'), sys.argv[1])")
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "2.png")], check=True,
                   timeout=300)
    data = [p.read_bytes() for p in (*paths, tmp_path / "2.png")]
    assert data[0] == data[1] == data[2]


def test_the_lqr_video_name_is_checked_before_any_work(tmp_path, capsys, monkeypatch):
    """A ``--video`` that is no .mp4 or .gif is refused in one line (exit 2) before an
    environment is made or the LQR designed."""
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "envs"))
    import lqr_hover

    def no_work(*args, **kwargs):
        raise AssertionError("work started before the output was checked")

    monkeypatch.setattr(lqr_hover.gym, "make", no_work)
    monkeypatch.setattr(lqr_hover, "PeriodicLQR", no_work)
    with pytest.raises(SystemExit) as exit_:
        lqr_hover.main(["--video", str(tmp_path / "lqr.avi")])
    assert exit_.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "--video" in lines[0] and ".mp4" in lines[0], lines
    assert list(tmp_path.iterdir()) == []


def test_an_interrupted_gif_encodes_nothing_and_leaves_no_file(tmp_path, monkeypatch):
    """A GIF writer keeps its frames until it closes and then encodes them all (a minute for
    a few thousand): a SIGTERM's exception must not wait for that, nor leave a file."""
    from PIL import Image

    from mjhover.viz.render import video_writer

    saved = []
    monkeypatch.setattr(Image.Image, "save", lambda self, *a, **k: saved.append(a))
    with pytest.raises(KeyboardInterrupt):
        with video_writer(tmp_path / "v.gif", 25) as append:
            for _ in range(5):
                append(np.zeros((16, 16, 3), np.uint8))
            raise KeyboardInterrupt
    assert saved == [] and list(tmp_path.iterdir()) == []
