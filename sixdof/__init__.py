"""sixdof: RGBGrasp's mode — 6-DoF parallel-jaw grasps detected on a fused point cloud.

Candidates are sampled on the cloud GPD's way and collision-checked with the shared hand (`candidates`),
labelled on the true meshes with the dataset's robust wrench resistance (`labels`), and scored by a small
PointNet on each candidate's points in the gripper frame (`network`); `detect` puts the three together.
"""

__all__: list[str] = []
