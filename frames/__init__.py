"""Frame and rotation math shared by every package (a leaf: it imports only numpy and numba).

World frame K_E as in the thesis: z up. Angles in radians, roll-pitch-yaw as in (2.1),
quaternions in (w, x, y, z) order. MAVLink's NED conversions live at the MAVLink edge, not here.
"""
