"""SLAM-relevance metrics of a video, and ground-truth metrics where ground truth exists.

* :mod:`.features` — keypoints per frame, frame-to-frame matches (raw, RANSAC inliers).
* :mod:`.sfm` — pycolmap structure from motion: registered fraction, points, tracks, error.
* :mod:`.dense` — a dense point cloud (plane-sweep stereo + open3d fusion); its size is the
  paper's headline figure.
* :mod:`.groundtruth` — PSNR/SSIM against a clean twin, ATE/RPE (Sim(3) Umeyama), cloud
  accuracy/completeness against the true geometry.
* :mod:`.trajectory` — TUM and SUBVO trajectory files.
* :mod:`.evaluate` — all of it for one sequence × enhancement method; :mod:`.summary` — the table.
* :mod:`.synthetic` — a small ray-cast scene with known geometry (tests, benchmark).
"""
