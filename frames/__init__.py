"""Frame and rotation math shared by every package (a leaf: it imports only numpy and numba).

World frame K_E as in the thesis: z up. Angles in radians, roll-pitch-yaw as in (2.1),
quaternions in (w, x, y, z) order. frames/ned.py is the one conversion to
MAVLink's NED/FRD, called only at the MAVLink edges.
"""
