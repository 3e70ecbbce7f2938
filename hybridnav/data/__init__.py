"""Datasets: RECON-schema HDF5, the visualnav processed format, generated data, samples and splits.

- recon.py: RECON's HDF5 schema, written for generated data and read for both; our extras
  (depth, camera, georeference, world seed) in a `hybridnav/` group RECON tools ignore.
- visualnav.py: `<traj>/N.jpg` + traj_data.pkl, unpickled with an allow-list (no code runs).
- generated.py / generate.py / explore.py: `hybridnav data generate` (exploration driver,
  resumable, manifest.json) and its reader.
- segments.py: the bad-row policy every reader shares: a trajectory is cut at NaN GNSS/pose rows
  and undecodable or mis-sized images into `<name>#<k>` pieces, short pieces dropped, one
  warning line per file; a bad file in a directory is skipped with one warning line; a bad
  single file, or nothing usable at all, is a one-line HybridnavError.
- samples.py / batch.py: the fixed, seeded ViNT-style sample index and the shared-frame batch.
- split.py: the saved train/validation/test split by trajectory. formats.py: which reader a path needs.
- bags/: `hybridnav data import-bag`, ROS 1 and ROS 2 bags (rosbags) resampled and cut into RECON files.
- gbpm_tiles.py: overhead tiles with coverage masks for the global model.
"""
