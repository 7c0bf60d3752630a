"""pytest puts this folder on sys.path, so that the tests here and in mavlink/ import vehicle_rig."""
