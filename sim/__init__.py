"""Bullet (pybullet) simulation harness of dr_qp: cloth, grippers, obstacles, world.

This package is the only place that imports pybullet; the controller package ``dr_qp`` never
does.  Import the submodules directly (``from dr_qp_sim.cloth import make_cloth``) so that importing
``sim`` alone stays cheap.
"""
