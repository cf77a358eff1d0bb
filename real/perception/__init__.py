"""Perception: what the rig's depth cameras and a hand estimator measure -> the model's particles.

    rig.py       calibration files per rig (configs/real/<rig>.yaml): intrinsics, extrinsics, workspace
    charuco.py   calibration from a ChArUco board (OpenCV): intrinsics, board pose, a whole rig's extrinsics
    cloud.py     depth -> fused world cloud -> crop, hand pixels, table RANSAC, outliers, clusters, normals
    surface.py   Poisson reconstruction (grid, or open3d as an optional extra), surface sampling, FPS
    object.py    the object pipeline: perceive_object(depths, cameras, config, workspace) -> particles
    memory.py    across frames: the object points no camera sees now (behind the hand) carried over
    hand.py      hand meshes (MANO-like, or files) -> particles with correspondences over the sequence
"""
