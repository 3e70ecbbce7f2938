"""ROS 1 and ROS 2 bags into RECON files (`hybridnav data import-bag`), read with rosbags, no ROS install.

- topics.py: the topics file (which topic is which stream, the rate, the tolerances), schema-checked.
- read.py: opening a bag and checking its topics; reading every message but the pixels, then the images.
- resample.py: topics at their own rates onto a rate_hz grid (nearest image, interpolated pose).
- cuts.py: where the recording is cut (dropped frames, odometry gaps, bad GNSS) and why.
- camera.py / tf.py / images.py: the pinhole model and undistortion, the camera pose from /tf_static,
  image messages as RGB.
- write.py: the pieces through hybridnav.data.recon's writer. summary.py: the per-bag report.
- importer.py: the whole conversion, every bag checked before any is written.
"""
