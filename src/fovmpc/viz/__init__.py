"""Watch a run: animations (GIF, MP4) and MCAP exports for Foxglove, from run logs and hil LCM logs.

Only :mod:`fovmpc.cli` imports this package.
"""
