"""The arm: its parameters, its symbolic model (M, C, G, fk, J, ...) and its URDF/MJCF.
"""
