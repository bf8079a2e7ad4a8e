"""Test support for the experiment: a planar capture attitude for the testbed, until the guidance has one.

The pipeline chooses the capture angle phi about the approach axis by the smallest |u_m^f| (Sec. 4.3), which on the
testbed tilts the arm's plane out of the table (phi = -1.733 rad there: the arm plane vertical, u_m^f = 0, the
contact mismatch 28 mm/s and 5 deg/s). The testbed needs the one phi that keeps the base's table normal (+x_b of
fss_3dof.urdf) along z_G. ``planar_planner`` runs ``capdet_mc.solve.solve_maneuver`` unchanged except for that phi
(closed form, below) and the real ``terminal_state`` at it. It is a stand-in for a guidance option the coordinator adds
(see the experiment's report); the shipped experiment code uses ``solve_maneuver`` itself.
"""

from __future__ import annotations

import numpy as np

import capdet_mc.solve as solve_module
from capdet_mc.guidance import terminal
from capdet_mc.model import conventions as cv


def planar_phi(geom: terminal.TerminalGeometry, axis: np.ndarray, normal_b: np.ndarray = np.array([1.0, 0.0, 0.0]),
               normal: np.ndarray = np.array([0.0, 0.0, 1.0])) -> float:
    """phi with R0(phi) normal_b = normal: the rotation about the (horizontal) approach axis that brings the base's
    normal up. It exists when axis is perpendicular to normal and d_b to normal_b (a planar arm)."""
    v = cv.quat_to_matrix(terminal._attitude(geom, axis, 0.0)) @ normal_b
    return float(np.arctan2(np.dot(axis, np.cross(v, normal)), np.dot(v, normal)))


def _select_planar(chaser, data, target, geom, q_r, w_r, kind, formulation, samples, q0_initial):  # noqa: ANN001, ANN202
    axis = cv.quat_to_matrix(q_r) @ target.grapple_axis_body
    return terminal.terminal_state(chaser, data, target, geom, q_r, w_r, kind, formulation, planar_phi(geom, axis))


def planar_planner(sc):  # noqa: ANN001, ANN201
    """solve_maneuver(sc) with the planar capture angle (see the module docstring)."""
    original = solve_module.select_terminal
    solve_module.select_terminal = _select_planar
    try:
        return solve_module.solve_maneuver(sc)
    finally:
        solve_module.select_terminal = original
