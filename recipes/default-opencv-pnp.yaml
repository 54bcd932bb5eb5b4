# The default recipe with OpenCV's RANSAC PnP (SQPnP minimal solver, LM refinement).
extends: default.yaml
name: default-opencv-pnp
description: Default recipe, PoseSolver swapped for OpenCV solvePnPRansac.
pose_solver:
  plugin: opencv_ransac
  params:
    method: sqpnp
    max_error_px: 8.0
