"""The picture of the robot: cell geometry (apam_gym/render/geometry.py) and frames (apam_gym/render/renderer.py)."""

from __future__ import annotations

import numpy as np
import pytest

from apam_gym.model.actuator import Apam
from apam_gym.render.geometry import arc_half_angle, membrane_outline, reach_box
from apam_gym.scene import load_scene

R, L0 = 0.0254, 0.0381  # the paper's geometry (m)
CONTACT = 2 * L0 / np.pi
SCENES = ("single", "triangle", "tripod", "tower")
IDS = {"single": "apam_gym/Single-v0", "triangle": "apam_gym/Triangle-v0",
       "tripod": "apam_gym/Tripod-v0", "tower": "apam_gym/Tower-v0"}


def _polyline_length(points: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))


# -- the membrane's outline ----------------------------------------------------------------


@pytest.mark.parametrize("l", [CONTACT * 1.000001, 0.026, 0.03, 0.035, 0.038, L0 * (1 - 1e-9)])
def test_free_arc_is_a_circular_arc_of_length_L0_between_the_rims(l):
    outline = membrane_outline(R, L0, l, points=4001)
    np.testing.assert_allclose(outline[0], [0.0, R], atol=1e-15)
    np.testing.assert_allclose(outline[-1], [l, R], atol=1e-15)  # the chord is the cell length
    assert _polyline_length(outline) == pytest.approx(L0, rel=1e-6)
    theta = arc_half_angle(l, L0)
    assert L0 * np.sin(theta) / theta == pytest.approx(l, rel=1e-12)  # eq. 12
    r = L0 / (2 * theta)
    centre = np.array([l / 2, R + np.sqrt(r**2 - (l / 2) ** 2)])  # eq. 13: outside the tube
    np.testing.assert_allclose(np.linalg.norm(outline - centre, axis=1), r, rtol=1e-9)
    assert np.all(outline[:, 1] <= R + 1e-15)  # it bows in towards the axis: an hourglass
    assert outline[len(outline) // 2, 1] == pytest.approx(R - r * (1 - np.cos(theta)), rel=1e-12)


def test_taut_membrane_is_straight_and_a_slack_one_is_not():
    np.testing.assert_array_equal(membrane_outline(R, L0, L0)[:, 1], R)
    nearly_taut = membrane_outline(R, L0, L0 * (1 - 1e-10))
    assert np.max(R - nearly_taut[:, 1]) < 1e-5 * L0  # sag ~ L0 sqrt(1 - l/L0)
    assert np.max(R - membrane_outline(R, L0, 0.9 * L0)[:, 1]) > 0.1 * L0


@pytest.mark.parametrize("l", [0.0005, 0.005, 0.012, 0.02, CONTACT * 0.99999])
def test_contact_shape_is_a_half_circle_of_diameter_l_with_the_rest_on_the_disks(l):
    outline = membrane_outline(R, L0, l, points=2001)
    on_disk = (L0 - np.pi * l / 2) / 2  # paper after eq. 7: c = R - (L0 - l pi / 2) / 2
    c = R - on_disk
    np.testing.assert_allclose(outline[:2], [[0.0, R], [0.0, c]], atol=1e-15)  # flat on one disk
    np.testing.assert_allclose(outline[-2:], [[l, c], [l, R]], atol=1e-15)  # and on the other
    half_circle = outline[1:-1]
    np.testing.assert_allclose(np.linalg.norm(half_circle - [l / 2, c], axis=1), l / 2, rtol=1e-12)
    assert half_circle[:, 1].min() == pytest.approx(c - l / 2, rel=1e-12)
    assert _polyline_length(outline) == pytest.approx(L0, rel=1e-6)


def test_the_two_shapes_meet_at_the_contact_length():
    arc = membrane_outline(R, L0, CONTACT * (1 + 1e-12), points=101)
    contact = membrane_outline(R, L0, CONTACT, points=101)
    np.testing.assert_allclose(contact[1:-1], arc, atol=1e-9 * L0)


@pytest.mark.parametrize("l", [0.003, 0.015, CONTACT, 0.0264, 0.032, 0.037])
def test_revolved_outline_has_the_models_chamber_volumes(l):
    """The picture's inner chamber, revolved about the axis, is the model's V_inner."""
    x, y = membrane_outline(R, L0, l, points=4001).T
    inner = np.sum(np.pi * np.diff(x) * (y[1:] ** 2 + y[1:] * y[:-1] + y[:-1] ** 2) / 3)  # frusta
    outer = np.pi * R**2 * l - inner
    assert outer == pytest.approx(float(Apam(radius=R, membrane_length=L0).outer_volume(l)), rel=1e-5)


@pytest.mark.parametrize("bad", [{"cell_length": -1e-4}, {"cell_length": 1.01 * L0},
                                 {"membrane_length": 2 * R}, {"points": 2}])
def test_outline_rejects_what_has_no_shape(bad):
    arguments = {"radius": R, "membrane_length": L0, "cell_length": 0.02} | bad
    with pytest.raises(ValueError, match=next(iter(bad))):
        membrane_outline(**arguments)


# -- the reach of a truss ------------------------------------------------------------------


def test_reach_box_of_the_single_actuator_is_its_guide_up_to_full_length():
    low, high = reach_box(load_scene("single"))
    np.testing.assert_allclose(low, [0.0, -4 * L0])
    np.testing.assert_allclose(high, [0.0, 4 * L0])  # on the vertical guide, cells * L0 away


@pytest.mark.parametrize("name", SCENES)
def test_every_node_stays_in_the_reach_box_under_bang_bang_actions(name):
    import gymnasium as gym

    env = gym.make(IDS[name], load="random")
    low, high = reach_box(env.unwrapped.scene)
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    for step in range(60):
        if step % 10 == 0:
            action = rng.choice([-1.0, 1.0], size=env.action_space.shape).astype(np.float32)
        env.step(action)
        positions = env.unwrapped.world.positions()
        assert np.all(positions >= low - 1e-3) and np.all(positions <= high + 1e-3)
    env.close()


# -- frames --------------------------------------------------------------------------------


@pytest.fixture(autouse=True)
def _headless_sdl(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")


def _env(name, **kwargs):
    import gymnasium as gym

    env = gym.make(IDS[name], render_mode="rgb_array", **kwargs)
    env.reset(seed=0)
    return env


def _renderer(env):
    from apam_gym.render.renderer import TrussRenderer

    return TrussRenderer(env.unwrapped.scene, "rgb_array", 50)


def _draw(env, renderer, target=None, load=(0.0, 0.0), time=0.0):
    """A frame of the env's world as it is now (target at the start's by default)."""
    model = env.unwrapped
    target = model.task.target(0) if target is None else target
    return renderer.draw(model.world, np.asarray(target), np.asarray(load, dtype=float), model.pneumatics,
                         time=time)


@pytest.mark.parametrize("name", SCENES)
def test_frames_keep_one_size_and_the_view_holds_the_whole_reach(name):
    from apam_gym.render.renderer import FRAME_SIZE

    env = _env(name, load="constant")
    shapes = {env.render().shape}
    renderer = env.unwrapped._renderer
    width, height = FRAME_SIZE
    low, high = reach_box(env.unwrapped.scene)
    if renderer.ground is not None:
        low[1] = max(low[1], renderer.ground)
    for corner in ([low[0], low[1]], [high[0], high[1]]):
        x, y = renderer.pixel(np.array(corner))
        assert renderer.view.collidepoint(x, y)
    for _ in range(5):
        env.step(np.ones(env.action_space.shape, dtype=np.float32))
        frame = env.render()
        shapes.add(frame.shape)
        assert frame.dtype == np.uint8
    env.reset(seed=1)
    shapes.add(env.render().shape)
    assert shapes == {(height, width, 3)}
    assert env.unwrapped._renderer is renderer  # one view, one scale, for every episode
    env.close()


def test_chambers_are_filled_with_the_colour_of_their_pressure():
    from apam_gym.render.renderer import pressure_colour

    env = _env("single")
    model = env.unwrapped
    world = model.world
    start, end = world.positions()[world.members[0]]
    cells = model.scene.apams[0].actuator.cells
    axis = (end - start) / np.linalg.norm(end - start)
    normal = np.array([-axis[1], axis[0]])
    cell = np.linalg.norm(end - start) / cells
    middle = start + 1.5 * cell * axis  # the middle of the second cell
    waist = membrane_outline(R, L0, cell)[:, 1].min()  # the membrane's closest approach to the axis
    lowest, highest = float(np.min(model.pneumatics.lower)), float(np.max(model.pneumatics.upper))
    renderer = _renderer(env)
    colours = {}
    for pressures in ([-60e3, 15e3], [-5e3, 15e3], [-60e3, 2e3]):
        world.pressures = np.array([pressures])
        frame = _draw(env, renderer)
        inner_x, inner_y = renderer.pixel(middle)
        outer_x, outer_y = renderer.pixel(middle + (waist + R) / 2 * normal)
        assert tuple(frame[inner_y, inner_x]) == pressure_colour(pressures[0], lowest, highest)
        assert tuple(frame[outer_y, outer_x]) == pressure_colour(pressures[1], lowest, highest)
        colours[tuple(pressures)] = (tuple(frame[inner_y, inner_x]), tuple(frame[outer_y, outer_x]))
    assert len({inner for inner, _ in colours.values()}) == 2
    assert len({outer for _, outer in colours.values()}) == 2
    env.close()


def test_the_frame_follows_the_apex():
    from apam_gym.render.renderer import NODE

    env = _env("triangle")
    model = env.unwrapped
    world = model.world
    renderer = _renderer(env)
    before = _draw(env, renderer)
    positions = world.positions()
    apex = model.scene.apex
    old_pixel = renderer.pixel(positions[apex])
    positions[apex] += [0.012, -0.008]
    world.set_state(positions, np.zeros_like(positions), world.pressures)
    after = _draw(env, renderer)
    new_pixel = renderer.pixel(positions[apex])
    assert tuple(after[new_pixel[1], new_pixel[0]]) == NODE
    assert tuple(before[new_pixel[1], new_pixel[0]]) != NODE
    assert tuple(after[old_pixel[1], old_pixel[0]]) != NODE
    env.close()


def test_the_time_is_written_in_the_top_left_corner_only():
    env = _env("tripod")
    renderer = _renderer(env)
    early, late = _draw(env, renderer, time=0.0), _draw(env, renderer, time=1.5)
    rows, columns = np.nonzero(np.any(early != late, axis=2))
    assert rows.size > 0
    assert rows.max() < 30 and columns.max() < 250
    env.close()


def test_the_load_arrow_grows_with_the_force_and_is_absent_without_one():
    from apam_gym.render.renderer import LOAD

    env = _env("triangle")
    renderer = _renderer(env)

    def load_pixels(force):
        frame = _draw(env, renderer, load=force)[: renderer.view.bottom]
        return int(np.sum(np.all(frame == LOAD, axis=2)))

    none, small, large = load_pixels([0.0, 0.0]), load_pixels([0.0, -2.0]), load_pixels([0.0, -6.0])
    assert none == 0
    assert large > 1.8 * small > 0
    env.close()


def test_record_video_writes_one_frame_per_step_and_the_reset(tmp_path):
    import gymnasium as gym
    import imageio.v2 as imageio  # moviepy's dependency: RecordVideo writes with it
    from gymnasium.wrappers import RecordVideo
    steps = 6
    env = RecordVideo(gym.make(IDS["triangle"], render_mode="rgb_array", max_episode_steps=steps),
                      video_folder=str(tmp_path / "videos"), episode_trigger=lambda episode: episode == 0)
    env.reset(seed=0)
    truncated = False
    while not truncated:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        assert not terminated
    env.close()
    videos = sorted((tmp_path / "videos").glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 0
    reader = imageio.get_reader(videos[0])
    try:
        frames = [frame for frame in reader]
    finally:
        reader.close()
    assert len(frames) == steps + 1
    assert frames[0].shape == (480, 640, 3)
