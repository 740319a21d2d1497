"""Vision: the ground robot's camera, a renderer of what it sees, and a fiducial detector (docs/vision.md).

A layer beside :mod:`fovmpc.sensors`; it imports only the layers below (config, checks, io) and NumPy/OpenCV.
"""
