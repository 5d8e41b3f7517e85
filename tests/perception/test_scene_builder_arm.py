"""The first frame may show the arm: the scene builder drops its points at q_start, so it never becomes an object."""

import numpy as np

from casco_app.cli import demo_world
from perception.evaluation import match_objects
from perception.scene_builder import SceneBuildOptions, build_scene

# the hand reaching over the front of the demo table, 26 cm above it: the camera sees forearm and hand
Q_OVER_TABLE = (0.0, 0.2, 0.0, -2.0, 0.0, 2.2, 0.785)


def test_the_arm_in_the_first_frame_is_masked_not_perceived_as_objects():
    true_scene, camera = demo_world(3, 6)
    frame = camera.render(true_scene, arm_q=np.asarray(Q_OVER_TABLE))

    seen = build_scene([frame], SceneBuildOptions(q_start=Q_OVER_TABLE, arm_margin=None, progress=False)).scene
    assert len(seen.objects) > len(true_scene.objects)  # unmasked, the arm's links are taken for objects
    assert (match_objects(seen, true_scene) < 0).any()

    built = build_scene([frame], SceneBuildOptions(q_start=Q_OVER_TABLE, progress=False)).scene
    match = match_objects(built, true_scene)
    assert len(built.objects) == len(true_scene.objects)
    assert sorted(match.tolist()) == list(range(len(true_scene.objects)))  # one-to-one with the true objects
    for i, j in enumerate(match):
        p, t = np.asarray(built.objects[i].pose.position), np.asarray(true_scene.objects[j].pose.position)
        assert np.linalg.norm(p[:2] - t[:2]) < 0.01, (built.objects[i].name, p, t)
