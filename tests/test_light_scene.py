"""The robot's environment (paper section 4): light patches or a panorama seen by an ERS-210 head."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from selfdev_torch.config import compose_config
from selfdev_torch.envs import LightScene
from selfdev_torch.outputs import Recorder
from selfdev_torch.rng import AgentRNG
from selfdev_torch.run import Simulation, build
from selfdev_torch.types import TRAJECTORY_KEYS, ConfigError

CONF = Path(__file__).resolve().parent.parent / "conf"
CPU = torch.device("cpu")


pytestmark = pytest.mark.usefixtures("one_thread_module")


def scene(**kwargs) -> LightScene:
    """One patch of intensity 1 on a black background, no noise; 2-degree pixels on a 40 x 30
    degree view (columns at pan offsets -19, -17, ..., 19; rows at tilt 14, 12, ..., -14)."""
    args = dict(
        positions=[[0.0, 0.0]],
        intensities=[1.0],
        widths=[3.0],
        background=0.0,
        background_contrast=0.0,
        fov=[40.0, 30.0],
        resolution=[20, 15],
        **NO_NOISE,
    )
    return LightScene(**{**args, **kwargs})


def reset(env: LightScene, agents: int = 1, seed: int = 0) -> torch.Tensor:
    return env.reset(agents, AgentRNG.for_population(seed, agents).child("environment"), CPU)


def run_trajectory(overrides: list[str], steps: int, agents: int) -> dict[str, np.ndarray]:
    cfg = compose_config([*overrides, f"steps={steps}", f"agents={agents}"])
    agent, env, device = build(cfg)
    recorder = Recorder(agents, steps, device, 50)
    Simulation(agent, env).run(steps, recorder, progress=False)
    recorder.flush()
    return recorder.trajectory()


# --- rendering and perception -------------------------------------------------------------


def test_brightest_pixel_is_where_the_patch_is():
    # head at (10, -5), patch at (17, -1): 7 deg right (column 13, offset 2*13-19 = 7) and 4 deg
    # up (row 5, offset 14-2*5 = 4) of the image centre
    env = scene(positions=[[17.0, -1.0]], initial_head=[10.0, -5.0])
    sensory = reset(env)
    assert sensory.tolist() == [[7.0, 4.0, 10.0, -5.0]]
    assert env.light().tolist() == [[17.0, -1.0]]
    image = env.render()
    assert image.shape == (1, 15, 20)
    assert divmod(int(image.flatten().argmax()), 20) == (5, 13)


def test_default_camera_is_the_ers210_at_44_by_36():
    env = LightScene(positions=[[0.0, 0.0]], intensities=[1.0], widths=[2.0], background=0.0)
    assert env.fov == (57.6, 47.8) and env.resolution == (44, 36)
    assert (env.pan_limits, env.tilt_limits) == ((-89.6, 89.6), (-82.0, 43.0))
    # pixel pitch 57.6/44 x 47.8/36 deg; column j is at pan offset (j + 0.5 - 22) pitches, row r
    # at tilt offset (18 - r - 0.5): the head at (-9.5, 5.5) pitches puts the patch at (0, 0) on
    # column 31, row 23
    pitch_pan, pitch_tilt = 57.6 / 44, 47.8 / 36
    env.initial_head = (-9.5 * pitch_pan, 5.5 * pitch_tilt)
    sensory = reset(env)[0]
    assert divmod(int(env.render()[0].flatten().argmax()), 44) == (23, 31)
    assert sensory[0].item() == pytest.approx((31 + 0.5 - 22) * pitch_pan, abs=1e-5)
    assert sensory[1].item() == pytest.approx((18 - 23 - 0.5) * pitch_tilt, abs=1e-5)
    expected = torch.tensor([[-28.8, 28.8], [-23.9, 23.9], [-89.6, 89.6], [-82.0, 43.0]])
    assert torch.allclose(env.sensory_ranges, expected)


@pytest.mark.parametrize(("pan", "tilt"), [(9.0, 6.0), (-9.0, 6.0), (9.0, -6.0), (-9.0, -6.0)])
def test_i_is_light_minus_head(pan, tilt):
    """A patch right of / above the head gives i > 0: i = light - h, as in the simulation."""
    env = scene(positions=[[20.0 + pan, -10.0 + tilt]], initial_head=[20.0, -10.0])
    i_dpan, i_dtilt, h_pan, h_tilt = reset(env)[0].tolist()
    assert (i_dpan, i_dtilt) == (pan, tilt)
    assert env.light()[0].tolist() == [h_pan + i_dpan, h_tilt + i_dtilt]


def test_the_brightest_of_several_patches_wins_and_the_background_fills_the_rest():
    env = scene(
        positions=[[-7.0, 0.0], [9.0, 2.0], [60.0, 0.0]], intensities=[0.5, 0.8, 2.0], widths=[2, 2, 2]
    )
    assert reset(env)[0, :2].tolist() == [9.0, 2.0]  # the third is out of view
    dark = scene(positions=[[80.0, 0.0]], background=0.2, background_contrast=0.2)
    image = (reset(dark), dark.render())[1]
    assert 0.1 < image.min() < image.max() < 0.3  # a dim textured scene, not black
    assert len(torch.unique(image)) == image.numel()  # so the brightest point is always defined


def test_step_moves_the_head_by_the_clipped_command_without_noise():
    env = scene(positions=[[10.0, 0.0]], motor_limits=[[-3, 3], [-2, 2]])
    reset(env, agents=2)
    sensory, truth = env.step(torch.tensor([[1.5, -1.0], [10.0, -10.0]]))
    assert env.head().tolist() == [[1.5, -1.0], [3.0, -2.0]]
    assert sensory[:, 2:].tolist() == [[1.5, -1.0], [3.0, -2.0]]
    # pixel columns at head + 1, 3, 5, ...: the nearest to the patch's pan 10 are 10.5 and 10
    assert truth["light_pan"].tolist() == [10.5, 10.0]
    assert torch.equal(torch.stack([truth["light_pan"], truth["light_tilt"]], -1), env.light())


def test_head_is_clipped_to_the_ers210_limits():
    env = scene(initial_head=[88.0, -80.0], motor_limits=[[-3, 3], [-3, 3]])  # default limits
    reset(env)
    for _ in range(3):
        sensory, _ = env.step(torch.tensor([[3.0, -3.0]]))
    assert torch.allclose(env.head(), torch.tensor([[89.6, -82.0]]))
    for _ in range(70):  # 179.2 deg of pan at 3 deg/step
        sensory, _ = env.step(torch.tensor([[-3.0, 3.0]]))
    assert torch.allclose(env.head(), torch.tensor([[-89.6, 43.0]]))
    assert torch.equal(sensory[:, 2:], env.head())  # measured = true without sensor noise


def test_zero_noise_is_deterministic():
    make = lambda: LightScene(**{**_light_scene_args(), **NO_NOISE})  # noqa: E731
    first, second = make(), make()
    s1, s2 = reset(first, 3, seed=0), reset(second, 3, seed=42)
    commands = torch.tensor([[1.0, 0.5], [-2.0, 3.0], [0.25, -1.0]])
    for _ in range(10):
        (s1, t1), (s2, t2) = first.step(commands), second.step(commands)
        assert torch.equal(s1, s2) and torch.equal(t1["light_pan"], t2["light_pan"])
    assert torch.allclose(first.head(), 10 * commands, atol=1e-5)
    assert torch.allclose(s1[:, 2:], 10 * commands, atol=1e-5)


NO_NOISE = dict(sensor_noise=0.0, motor_noise=0.0, motor_noise_relative=0.0, pixel_noise=0.0)


def _light_scene_args() -> dict:
    cfg = compose_config(["env=light_scene"]).env
    return {key: value for key, value in cfg.items() if key != "_target_"}


def test_noise_has_the_configured_spread():
    agents, steps = 2000, 5
    env = scene(sensor_noise=0.5, motor_noise=0.3, initial_head=[0.0, 0.0])
    sensory = reset(env, agents)
    assert (sensory[:, 2:] - env.head()).std().item() == pytest.approx(0.5, rel=0.05)
    moves = []
    for _ in range(steps):
        before = env.head()
        sensory, _ = env.step(torch.full((agents, 2), 1.0))
        moves.append(env.head() - before)
        assert (sensory[:, 2:] - env.head()).std().item() == pytest.approx(0.5, rel=0.05)
    moves = torch.stack(moves)
    assert moves.mean().item() == pytest.approx(1.0, abs=0.01)
    assert moves.std().item() == pytest.approx(0.3, rel=0.05)
    # proportional noise: a command of 2 with 20% noise moves by 2 +- 0.4
    env = scene(motor_noise_relative=0.2)
    reset(env, agents)
    env.step(torch.full((agents, 2), 2.0))
    assert env.head().std().item() == pytest.approx(0.4, rel=0.05)


def test_noise_comes_from_each_agents_own_stream():
    env = scene(sensor_noise=0.5, motor_noise=0.3, pixel_noise=0.01, background=0.2)
    alone = scene(sensor_noise=0.5, motor_noise=0.3, pixel_noise=0.01, background=0.2)
    population, single = reset(env, 4, seed=3), reset(alone, 1, seed=5)
    assert torch.equal(population[2], single[0])
    command = torch.tensor([[1.0, -1.0]])
    for _ in range(5):
        population, _ = env.step(command.expand(4, 2))
        single, _ = alone.step(command)
        assert torch.equal(population[2], single[0])


def test_state_dict_restores_the_scene_and_its_noise():
    env = LightScene(**_light_scene_args())
    reset(env, 2)
    env.step(torch.tensor([[1.0, 1.0], [-1.0, 0.0]]))
    state = env.state_dict()
    after, _ = env.step(torch.tensor([[2.0, 0.0], [0.0, 2.0]]))
    env.load_state_dict(state)
    again, _ = env.step(torch.tensor([[2.0, 0.0], [0.0, 2.0]]))
    assert torch.equal(after, again)


# --- the scene's maxima and the image variant ----------------------------------------------


def test_maxima_are_the_patch_centres():
    positions = [[12.0, 6.0], [40.0, -8.0], [-70.0, -22.0]]
    env = scene(positions=positions, intensities=[1, 1, 1], widths=[4, 4, 4])
    assert env.maxima().tolist() == positions
    shipped = LightScene(**_light_scene_args())
    assert shipped.maxima().tolist() == _light_scene_args()["positions"]


def test_preset_scene_has_lights_outside_the_initial_view_and_within_reach():
    env = LightScene(**_light_scene_args())
    centres = env.maxima()
    (pmin, pmax), (tmin, tmax) = env.pan_limits, env.tilt_limits
    assert ((centres[:, 0] >= pmin) & (centres[:, 0] <= pmax)).all()  # the head can centre each
    assert ((centres[:, 1] >= tmin) & (centres[:, 1] <= tmax)).all()
    head = torch.tensor(env.initial_head)
    outside = ((centres - head).abs() > torch.tensor(env.fov) / 2).any(-1)
    assert outside.sum() >= 4 and (~outside).sum() >= 1
    assert len(set(_light_scene_args()["intensities"])) > 1


def image_env(**kwargs) -> LightScene:
    args = {
        key: value
        for key, value in compose_config(["env=light_scene_image"]).env.items()
        if key != "_target_"
    }
    return LightScene(**{**args, **NO_NOISE, **kwargs})


def test_shipped_panorama_is_small_and_is_what_the_script_writes():
    from PIL import Image

    path = CONF / "env" / "scenes" / "office.png"
    assert path.stat().st_size < 20_000
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "make_panorama", CONF.parent / "scripts" / "make_panorama.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    with Image.open(path) as picture:
        shipped = np.asarray(picture.convert("L")).astype(int)
    assert np.abs(shipped - module.panorama().astype(int)).max() <= 1


def test_image_scene_perceives_its_brightest_region():
    # the brightest patch of light_scene.yaml, (66, 16), is the brightest region of the panorama
    env = image_env(initial_head=[60.0, 10.0])
    sensory = reset(env)
    light = env.light()[0]
    assert math.dist(light.tolist(), [66.0, 16.0]) < 2.5
    assert sensory[0, :2].tolist() == pytest.approx((light - torch.tensor([60.0, 10.0])).tolist())
    # bilinear sampling: the image scene at pixel centres is the image itself
    assert env.scene.intensity(torch.tensor([-119.0]), torch.tensor([69.0])).item() == pytest.approx(
        env.scene.pixels[0, 0].item()
    )


def test_image_maxima_are_the_lights_of_the_photographed_scene():
    found = image_env().maxima()
    centres = torch.tensor(_light_scene_args()["positions"])
    assert found.shape == centres.shape
    distance = torch.cdist(centres, found)  # (K, K): each centre has a maximum within 2 degrees
    assert (distance.min(1).values < 2.0).all() and (distance.min(0).values < 2.0).all()
    assert math.dist(found[0].tolist(), [66.0, 16.0]) < 2.0  # brightest first


def test_any_image_file_can_be_the_scene(tmp_path):
    from PIL import Image

    pixels = np.zeros((30, 60), dtype=np.uint8)
    pixels[10, 45] = 255  # one bright pixel: x 45 of 60 over pan [-90, 90], y 10 of 30 over tilt [-45, 45]
    Image.fromarray(pixels).convert("RGB").save(tmp_path / "one.png")
    env = image_env(image=str(tmp_path / "one.png"), image_pan=[-90.0, 90.0], image_tilt=[-45.0, 45.0])
    assert env.maxima().tolist() == [[46.5, 13.5]]  # pixel centre: -90 + 45.5 * 3, 45 - 10.5 * 3
    env.initial_head = (40.0, 10.0)
    reset(env)
    assert math.dist(env.light()[0].tolist(), [46.5, 13.5]) < 1.5


# --- through the config: population, preset, errors ------------------------------------------


def test_population_equals_each_agent_alone():
    seed, steps = 5, 100
    population = run_trajectory(["env=light_scene", f"seed={seed}"], steps, agents=3)
    for i in range(3):
        alone = run_trajectory(["env=light_scene", f"seed={seed + i}"], steps, agents=1)
        for key in TRAJECTORY_KEYS:
            np.testing.assert_allclose(population[key][i], alone[key][0], rtol=0, atol=1e-5, err_msg=key)
    assert population["h_pan"].std() > 0  # the heads did move


def test_aibo_preset_composes_builds_and_runs():
    cfg = compose_config(["experiment=aibo"])
    assert cfg.name == "aibo" and cfg.steps == 3000
    assert cfg.env._target_ == "selfdev_torch.envs.LightScene"
    assert list(cfg.motivation.reward.alpha) == [1.0, 1.0, 1.0, 1.0, 0.0, 0.0]
    trajectory = run_trajectory(["experiment=aibo"], steps=20, agents=2)
    for key in TRAJECTORY_KEYS:
        assert trajectory[key].shape == (2, 20) and np.isfinite(trajectory[key]).all(), key
    assert (np.abs(trajectory["i_dpan"]) <= 28.8).all() and (np.abs(trajectory["i_dtilt"]) <= 23.9).all()


BAD = {
    "env.widths=[4,5]": "env.widths",
    "env.widths=[4,5,6,5,5,4,0]": "env.widths[6]",
    "env.intensities=[1]": "env.intensities",
    "env.positions=[[1,2],[3]]": "env.positions[1]",
    "env.positions=[]": "env.positions",
    "env.resolution=[0,36]": "env.resolution[0]",
    "env.resolution=[44]": "env.resolution",
    "env.fov=[57.6,0]": "env.fov[1]",
    "env.initial_head=[0,50]": "env.initial_head[1]",
    "env.sensor_noise=-1": "env.sensor_noise",
    "env.pan_limits=[10,-10]": "env.pan_limits",
    "env.image=no/such/file.png": "env.image",
    "env.scene_seed=-1": "env.scene_seed",
}


@pytest.mark.parametrize("override", sorted(BAD))
def test_bad_values_name_their_key(override):
    with pytest.raises(ConfigError) as error:
        build(compose_config(["env=light_scene", override]))
    assert error.value.key == BAD[override]


def test_bad_image_values_name_their_key(tmp_path):
    (tmp_path / "junk.png").write_text("not an image")
    for override, key in {
        f"env.image={tmp_path / 'junk.png'}": "env.image",
        "env.image_pan=[5,5]": "env.image_pan",
        "env.positions=[[0,0]]": "env.image",  # patches and an image: one or the other
    }.items():
        with pytest.raises(ConfigError) as error:
            build(compose_config(["env=light_scene_image", override]))
        assert error.value.key == key, override


@pytest.mark.parametrize("name", ["light_scene", "light_scene_image"])
def test_every_key_of_the_env_configs_is_commented(name):
    for line in (CONF / "env" / f"{name}.yaml").read_text().splitlines():
        if re.match(r"^[a-z_]+:", line) and not line.startswith(("_target_", "defaults")):
            assert "#" in line, line
