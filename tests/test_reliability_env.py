"""Issue 19, round 2 of the reliability pass: env configs that failed only at reset (the
front-end's palette, a marginal RandomSceneSpec) and two touching same-colour discs taken
for one feature.  Each test is a regression of one defect (the number in the issue)."""
import hashlib
import re

import gymnasium as gym
import numpy as np
import pytest

import vservo_gym  # noqa: F401  (registers the envs)
from vservo_gym.envs.benchmark import SETTINGS
from vservo_gym.sim.scenes import RandomSceneSpec
from vservo_gym.vision.camera import CameraIntrinsics
from vservo_gym.vision.pixels import ImageOptions, extract, render

ENV = "vservo/Parking-v1"
DEFAULT = ((234, 22, 128), (189, 189, 6), (22, 234, 128), (67, 67, 250))
CAM = CameraIntrinsics(fu=800.0, fv=800.0, u0=390.0, v0=291.0, width=780, height=582)
ROSE = (234, 22, 128)


def _make(**kw):
    return gym.make(ENV, **kw)


# ----------------------------------------------------------------------------- defect 6: the front-end's palette
@pytest.mark.parametrize("mode", ["frontend", "image+frontend"])
@pytest.mark.parametrize("n", [5, 6, 8])
def test_more_features_than_colours_refused_at_make(mode, n):
    """Was: accepted; reset() then raised 'extract colours 0 and 4 differ in hue' naming neither."""
    with pytest.raises(ValueError, match=rf"^observation='{re.escape(mode)}': n_features={n}: {n} features need {n} distinct "
                                         r"colours .* but image_options\.colours has 4 "):
        _make(scene="random", n_features=n, observation=mode)
    with pytest.raises(ValueError, match=rf"n_features={n}"):
        gym.make_vec(ENV, num_envs=2, vectorization_mode="vector_entry_point", scene="random", n_features=n, observation=mode)


def test_fix_in_the_message_fits_the_hue_tolerance():
    """Up to 6 colours fit 53 deg apart: the message says how; beyond, that they cannot."""
    with pytest.raises(ValueError, match=r"pass image_options=ImageOptions\(colours=\.\.\.\) with 6 colours at least 53 deg"):
        _make(scene="random", n_features=6, observation="frontend")
    with pytest.raises(ValueError, match=r"at most 6 colours fit at frontend_options\.hue_tolerance=0\.5"):
        _make(scene="random", n_features=7, observation="frontend")
    with pytest.raises(ValueError, match=r"^observation='frontend': the scene's 4 features need 4 distinct colours"):
        _make(scene="experiment", observation="frontend", image_options=ImageOptions(colours=DEFAULT[:2]))


@pytest.mark.parametrize("bad,i,why", [
    ((128, 128, 128), 1, r"is \(nearly\) grey \(chroma 0 < 20\): the front-end .* cannot separate it"),
    ((255, 255, 255), 1, r"is \(nearly\) grey"), ((0, 0, 0), 1, r"is \(nearly\) grey"),
    ((140, 128, 128), 1, r"is \(nearly\) grey \(chroma 10 < 20\)"),
])
def test_grey_colour_refused_at_make_naming_its_index(bad, i, why):
    pal = (DEFAULT[0], bad) + DEFAULT[2:]
    with pytest.raises(ValueError, match=rf"^image_options\.colours\[{i}\] \({', '.join(map(str, bad))}\) {why}"):
        _make(scene="random", n_features=4, observation="frontend", image_options=ImageOptions(colours=pal))


@pytest.mark.parametrize("second,what,gap", [(ROSE, "are the same colour", 0), ((230, 30, 120), "are too similar", 3)])
def test_duplicate_or_similar_colours_refused_naming_both_and_the_gap(second, what, gap):
    pal = (ROSE, DEFAULT[2], second)
    msg = (rf"^image_options\.colours\[0\] \(234, 22, 128\) and image_options\.colours\[2\] \({', '.join(map(str, second))}\) "
           rf"{what}: they differ in hue by {gap} deg, less than the minimum 53 deg \(twice the front-end's hue_tolerance 0\.5\)")
    with pytest.raises(ValueError, match=msg):
        _make(scene="paper", observation="frontend", image_options=ImageOptions(colours=pal))


def test_palette_rule_is_the_extractors():
    """One home: the env's make-time message is the extractor's own, only the name differs."""
    pal = ((234, 22, 128), (128, 128, 128), (22, 234, 128))
    with pytest.raises(ValueError) as env_err:
        _make(scene="paper", observation="frontend", image_options=ImageOptions(colours=pal))
    with pytest.raises(ValueError) as ext_err:
        extract(np.zeros((582, 780, 3), np.uint8), CAM, pal)
    assert str(env_err.value).replace("image_options.colours", "extract colours") == str(ext_err.value)


def test_valid_palettes_still_accepted():
    """The default palette up to 4 features, a 2-colour one for 2 features, and a palette whose
    unused colour is grey (only the features' colours matter): made, reset, stepped."""
    for kw in [dict(scene="random", n_features=4), dict(scene="random", n_features=2, image_options=ImageOptions(colours=(ROSE, DEFAULT[2]))),
               dict(scene="paper", image_options=ImageOptions(colours=DEFAULT[:3] + ((128, 128, 128),))),
               dict(scene="paper", observation="image")]:
        env = _make(observation=kw.pop("observation", "frontend"), **kw)
        env.reset(seed=0)
        env.step(np.zeros(2, np.float32))


# ----------------------------------------------------------------------------- defect 7: a marginal RandomSceneSpec
@pytest.mark.parametrize("y_range", [(1, 2), (-2, -1)])
def test_marginal_random_spec_refused_at_make_with_the_failing_fraction(y_range):
    """Was: y_range=(1, 2) accepted, then reset failed on 54 of 200 seeds (27 %)."""
    lo, hi = (float(v) for v in y_range)
    msg = (rf"^random_spec RandomSceneSpec\(y_range=\({lo}, {hi}\)\): about (\d+) % of seeds give no valid scene \(.*; most "
           r"candidates have a point outside the image at the goal: widen x_range / y_range / z_range .*, or raise max_tries to \d+\)$")
    with pytest.raises(ValueError, match=msg) as err:
        _make(scene="random", random_spec=RandomSceneSpec(y_range=y_range))
    assert 15 <= int(re.match(msg, str(err.value)).group(1)) <= 45  # ~27 % measured on 200 seeds
    with pytest.raises(ValueError, match=r"^random_spec RandomSceneSpec\(y_range="):
        gym.make_vec(ENV, num_envs=2, vectorization_mode="vector_entry_point", scene="random",
                     random_spec=RandomSceneSpec(y_range=y_range))


def test_refused_spec_works_with_the_max_tries_the_message_names():
    """The suggested max_tries makes the same region feasible: accepted, and no seed fails."""
    with pytest.raises(ValueError) as err:
        _make(scene="random", random_spec=RandomSceneSpec(y_range=(1, 2)))
    tries = int(re.search(r"raise max_tries to (\d+)", str(err.value)).group(1))
    env = _make(scene="random", random_spec=RandomSceneSpec(y_range=(1, 2), max_tries=tries))
    for seed in range(30):
        env.reset(seed=seed)


def test_start_pose_spec_names_the_start_ranges():
    with pytest.raises(ValueError, match=r"about 100 % of seeds .* a point out of view from the start: widen or move start_x"):
        _make(scene="random", random_spec=RandomSceneSpec(start_h=(0.9, 1.2)))


# digests of the first episodes' points and start poses, recorded on the code before this change
_SCENES = {"default": "544bb0b40ff23387", "benchmark": "8bd7f5ca77bc4313", "noise_2px": "8bd7f5ca77bc4313",
           "dropout_0.3": "8bd7f5ca77bc4313", "narrow_fov": "241501e280356b2e"}


def _digest(env, seeds):
    h = hashlib.sha256()
    for s in range(seeds):
        env.reset(seed=s)
        h.update(np.round(env.unwrapped.scene_points, 9).tobytes())
        h.update(np.round(env.unwrapped.pose, 9).tobytes())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("name", sorted(_SCENES))
def test_default_and_benchmark_specs_accepted_with_the_same_scenes(name):
    env = _make(scene="random") if name == "default" else gym.make(SETTINGS[name].id)
    assert _digest(env, 10 if name == "default" else 5) == _SCENES[name]


# ----------------------------------------------------------------------------- defect 15: two touching same-colour discs
def _pair(u, v, X, d, angle=0.0, **opts):
    """Two discs of one colour at depth X, centres d px apart along ``angle``; the image and both centres."""
    def at(uu, vv):
        return [X, (CAM.u0 - uu) * X / CAM.fu, (CAM.v0 - vv) * X / CAM.fv]
    c = np.array([[u, v], [u + d * np.cos(angle), v + d * np.sin(angle)]])
    img = render(np.array([at(*c[0]), at(*c[1])]), np.tile([1.0, 0, 0], (2, 1)), CAM, ImageOptions(colours=(ROSE,), **opts))
    return img, c


@pytest.mark.parametrize("opts", [{}, {"blur_sigma": 1.0, "noise_std": 3.0}, {"background": "texture"}])
@pytest.mark.parametrize("angle", [0.0, 0.7, np.pi / 2])
def test_touching_same_colour_discs_are_not_one_feature(opts, angle):
    """Was: one visible feature midway, 12 px from either disc (radius 12 px, touching)."""
    img, _ = _pair(400, 300, 2.0, 24.0, angle, **opts)
    uv, vis, info = extract(img, CAM, [ROSE])
    assert not vis[0] and info["reason"] == ["ambiguous"] and info["ambiguous"][0] and info["n_blobs"][0] == 1
    assert info["waist"][0] > 0.25 and (uv == 0).all()


def test_separate_discs_and_one_tilted_disc_are_unchanged():
    """Apart: two blobs (ambiguous, as before); one disc, even seen at 70 deg: visible, no waist."""
    img, _ = _pair(400, 300, 2.0, 40.0)
    assert extract(img, CAM, [ROSE])[2]["reason"] == ["ambiguous"]
    n = np.array([[np.cos(1.2), np.sin(1.2), 0.0]])
    img = render(np.array([[1.5, 0.0, 0.0]]), n, CAM, ImageOptions(colours=(ROSE,), blur_sigma=0.8))
    uv, vis, info = extract(img, CAM, [ROSE])
    assert vis[0] and info["waist"][0] < 0.05 and np.abs(uv[0] - (CAM.u0, CAM.v0)).max() < 0.5


def test_merge_dip_option():
    """merge_dip=1 turns the test off (the old answer: the midpoint); it is checked like the others."""
    from vservo_gym.vision.pixels import FrontendOptions

    img, c = _pair(400, 300, 2.0, 24.0)
    uv, vis, _ = extract(img, CAM, [ROSE], FrontendOptions(merge_dip=1.0))
    assert vis[0] and np.abs(uv[0] - c.mean(0)).max() < 0.5
    with pytest.raises(ValueError, match=r"^frontend merge_dip must be in \(0, 1\], got 0"):
        FrontendOptions(merge_dip=0)
