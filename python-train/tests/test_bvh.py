"""BVH reader, forward kinematics and keypoint maps, on real CMU mocap and on hand-made files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ipmg.bvh import BVHError, load_bvh, load_keypoints

FIX = Path(__file__).resolve().parent / "fixtures" / "cmu-mocap"
CMU = FIX / "scaled_131_01_first240.bvh"

TINY = """HIERARCHY
ROOT Root
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Arm
  {
    OFFSET 1 0 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    End Site
    {
      OFFSET 0 2 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.5
0 0 0 0 0 0 0 0 0
1 2 3 90 0 0 0 0 90
"""


def test_cmu_parse_counts_and_rate() -> None:
    b = load_bvh(CMU)
    assert b.frames == 240
    assert abs(b.fps - 120.0) < 0.01
    assert len(b.joints) == 31 + 7  # 31 joints + 7 End Sites (toes, head, fingers, thumbs)
    assert b.joints[0].name == "Hips" and b.joints[0].parent == -1
    assert b.motion.shape == (240, 6 + 30 * 3)


def test_cmu_forward_kinematics_is_rigid_and_roots_at_the_channels() -> None:
    b = load_bvh(CMU)
    _rots, pos = b.global_transforms()
    np.testing.assert_allclose(pos[0, 0], [0.295202, 0.953915, -1.913373], atol=1e-9)
    for i, j in enumerate(b.joints):
        if j.parent < 0:
            continue
        d = np.linalg.norm(pos[:, i] - pos[:, j.parent], axis=-1)
        np.testing.assert_allclose(d, np.linalg.norm(j.offset), atol=1e-9, err_msg=j.name)


def test_tiny_rotations_follow_channel_order(tmp_path: Path) -> None:
    p = tmp_path / "tiny.bvh"
    p.write_text(TINY)
    b = load_bvh(p)
    assert [j.name for j in b.joints] == ["Root", "Arm", "Arm_End"]
    _r, pos = b.global_transforms()
    np.testing.assert_allclose(pos[0], [[0, 0, 0], [1, 0, 0], [1, 2, 0]], atol=1e-12)
    # frame 1: root at (1,2,3) rotated 90 deg about z: x -> y; arm rotated 90 deg about x: y -> z
    np.testing.assert_allclose(pos[1, 1], [1, 3, 3], atol=1e-12)
    np.testing.assert_allclose(pos[1, 2], [1, 3, 5], atol=1e-12)


def test_keypoint_map_places_dog_keypoints_z_up_at_30fps() -> None:
    kp, fps, names = load_keypoints(CMU, FIX / "keypoints.toml")
    assert fps == 30.0 and kp.shape == (60, 20, 3) and names[7] == "Withers"
    b = load_bvh(CMU)
    _r, pos = b.global_transforms()
    head = pos[::4, b.index("Head")]
    # y up -> z up: (x, y, z) -> (x, -z, y); the eye offset has length |(0.03, 0.08, 0.08)|
    head_z = np.stack([head[:, 0], -head[:, 2], head[:, 1]], -1)
    np.testing.assert_allclose(
        np.linalg.norm(kp[:, 0] - head_z, axis=-1), np.linalg.norm([0.03, 0.08, 0.08]), atol=1e-6
    )
    withers = pos[::4, b.index("Chest2")]
    np.testing.assert_allclose(kp[:, 7, 2], withers[:, 1], atol=1e-6)
    assert 0.9 < float(kp[:, 7, 2].mean()) < 1.6  # a standing human's chest height in metres


def test_bad_files_name_the_file(tmp_path: Path) -> None:
    p = tmp_path / "cut.bvh"
    p.write_text(TINY.replace("1 2 3 90 0 0 0 0 90\n", "1 2 3\n"))
    with pytest.raises(
        BVHError, match=r"cut\.bvh: MOTION has 12 values, expected 2 frames x 9 channels"
    ):
        load_bvh(p)
    q = tmp_path / "x.bvh"
    q.write_text("hello")
    with pytest.raises(BVHError, match="x.bvh: does not start with HIERARCHY"):
        load_bvh(q)
    m = tmp_path / "map.toml"
    m.write_text('[[keypoint]]\nname = "a"\njoint = "Nope"\n')
    with pytest.raises(BVHError, match="joint 'Nope' is not in"):
        load_keypoints(CMU, m)
