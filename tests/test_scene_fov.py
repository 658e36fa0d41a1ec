"""validate_scene and the simulator share one field-of-view test (core.geometry.in_view)."""
import numpy as np
import pytest

from vservo_gym.sim.scenes import PAPER_CAMERA, Scene, validate_scene

# 1 m ahead on the right image border: Eq. (3) rounds its pixel u to exactly 680 (= width,
# inside the inclusive pixel bounds), while its normalized y lies 1 ulp beyond the image box
EDGE = [1.0, -0.4857142857142858, 0.0]


def test_validate_scene_rejects_a_point_the_simulator_does_not_see_at_the_goal():
    # 0.5.0 validated the point in pixels and accepted the scene, yet its kernel's desired
    # image left the point out: the scene promised a feature the goal view never showed
    scene = Scene("edge", np.array([EDGE, [2.0, 0.0, 0.1], [2.0, 0.3, -0.1]]), np.array([-1.0, 0.0, 0.0]), PAPER_CAMERA)
    with pytest.raises(ValueError, match=r"features \[0\] are outside the image"):
        validate_scene(scene)


def test_the_edge_point_is_outside_the_simulators_view():
    from vservo_gym.core.geometry import in_view, project

    X, m = project(np.array([EDGE]), np.zeros(3))
    assert PAPER_CAMERA.to_pixels(m)[0, 0] == PAPER_CAMERA.width  # the pixel test's inclusive bound
    assert not in_view(X, m, PAPER_CAMERA.image_box(), 0.2)[0]
