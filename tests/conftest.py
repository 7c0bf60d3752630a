"""pytest puts this folder on sys.path (so tests import flight_helpers); no shared fixtures yet."""
