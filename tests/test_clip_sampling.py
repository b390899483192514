"""sample_clip: a clip's local transforms between and beyond its frames."""

import numpy as np
from scipy.spatial.transform import Rotation

from sketchanim.engine.clip import Clip, sample_clip


def _clip() -> Clip:
    angles = np.array([[0.0, 10.0], [90.0, 20.0], [180.0, 60.0]])
    rotations = Rotation.from_euler("z", angles.reshape(-1, 1), degrees=True).as_quat()
    translations = np.arange(18, dtype=np.float64).reshape(3, 2, 3)
    return Clip(
        fps=1.0,
        times=np.array([0.0, 1.0, 3.0]),
        rotations=rotations.reshape(3, 2, 4),
        translations=translations,
        scales=1.0 + translations / 10.0,
        joint_names=("a", "b"),
    )


def test_frames_come_back_exactly_and_ends_are_held():
    clip = _clip()
    sample = sample_clip(clip, np.array([-2.0, 0.0, 1.0, 3.0, 7.0]))
    pick = [0, 0, 1, 2, 2]
    np.testing.assert_array_equal(sample.rotations, clip.rotations[pick])
    np.testing.assert_array_equal(sample.translations, clip.translations[pick])
    np.testing.assert_array_equal(sample.scales, clip.scales[pick])


def test_between_frames_is_linear_and_along_the_shortest_arc():
    clip = _clip()
    sample = sample_clip(clip, np.array([0.25, 2.0]))
    angles = Rotation.from_quat(sample.rotations.reshape(-1, 4)).as_euler("xyz", degrees=True)
    np.testing.assert_allclose(angles[:, 2], [22.5, 12.5, 135.0, 40.0], atol=1e-9)
    np.testing.assert_allclose(
        sample.translations[1], (clip.translations[1] + clip.translations[2]) / 2
    )
    np.testing.assert_allclose(sample.scales[0], 0.75 * clip.scales[0] + 0.25 * clip.scales[1])


def test_a_single_pose_is_every_time():
    clip = _clip()
    one = Clip(
        1.0,
        clip.times[:1],
        clip.rotations[:1],
        clip.translations[:1],
        clip.scales[:1],
        clip.joint_names,
    )
    sample = sample_clip(one, np.array([0.0, 5.0]))
    np.testing.assert_array_equal(sample.rotations, clip.rotations[[0, 0]])
