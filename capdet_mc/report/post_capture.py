"""The post-capture section of the campaign report (Sec. 3.3): per rate and terminal-velocity formulation,
the distributions of the peak grasp force, the combined body's residual rate relative to the target's initial rate,
and the joint torque needed (over its limit) at closing and for the deceleration alone
(:mod:`capdet_mc.verification.postcapture`, ``pc_*`` columns)."""

from __future__ import annotations

from . import stats as S
from .common import present, quantile_table, reference_subset, varying, with_rows
from .data import Campaign
from .document import Doc
from .figures_dist import Panel, boxes

#: the quantities drawn: column, label, reference lines
QUANTITIES = (
    ("pc_grasp_force_peak", "peak grasp force [N]", ()),
    ("pc_combined_rate_rel", "combined rate after deceleration\n/ target's initial rate [-]", ((0.01, "1 %"),)),
    ("pc_joint_torque_ratio", "peak joint torque / limit\n(closing included) [-]", ((1.0, "limit"),)),
    ("pc_joint_torque_decel_ratio", "joint torque / limit\n(deceleration alone) [-]", ((1.0, "limit"),)),
)
#: rows above these exceed the joint torque limits or leave more than 1 % of the tumble
LIMITS = {"pc_joint_torque_ratio": 1.0, "pc_joint_torque_decel_ratio": 1.0, "pc_combined_rate_rel": 0.01}


def post_capture(c: Campaign, d: Doc) -> None:
    """The section; absent when no job ran the post-capture simulation."""
    if not present(c.df, "pc_grasp_force_peak"):
        return
    df, _, chosen = reference_subset(c, keep=("strategy", "wait_criterion", "t_f", "rate_deg_s", "terminal_velocity", "maneuver"))
    df = df[S.categorize(df) == "feasible"]
    df = df[df["pc_grasp_force_peak"].notna()]
    series = varying(df, "maneuver") + ["terminal_velocity"]
    d.md("## Post-capture: grasp, deceleration, drift")
    d.md(
        "The capture simulated after every feasible plan: the gripper closes at t_f (a stiff, damped 6-DoF contact), the "
        "joints decelerate to rest, the combined body drifts. Per rate and terminal-velocity formulation"
        + (" and maneuver kind" if "maneuver" in series else "")
        + ", every t_f and start rule pooled: the peak grasp force "
        "(the closing transient absorbs the contact velocity mismatch), the combined body's rate after the deceleration "
        "over the target's initial rate (capture-and-detumble: below 1 %; capture-only keeps the tumble), and the joint "
        "torques over their limits, closing transient included and for the deceleration alone. " + with_rows(chosen)
    )
    cols = [q for q in QUANTITIES if present(df, q[0])]
    panels = [Panel(col, label, log=True, refs=refs) for col, label, refs in cols]
    p = boxes(df, d.fig_path("post_capture"), panels=panels, series=series, title="Post-capture loads and residual rate")
    d.fig(p, "post-capture distributions")
    by = [*series, "rate_deg_s"]
    t = quantile_table(df, [q[0] for q in cols], by, "quantity")
    d.table("post_capture", t, "Post-capture quantities per " + ", ".join(by) + " over the feasible cases")
    lim = {k: v for k, v in LIMITS.items() if present(df, k)}
    e = S.exceed_counts(df, lim, by)
    tot = S.exceed_counts(df, lim, [])
    lines = []
    for col, what in (
        ("pc_joint_torque_ratio", "exceed a joint torque limit (closing included)"),
        ("pc_joint_torque_decel_ratio", "exceed a joint torque limit in the deceleration alone"),
        ("pc_combined_rate_rel", "keep more than 1 % of the target's initial rate"),
    ):
        if col in lim:
            lines.append(f"{int(tot[f'{col}_over'].iloc[0])} of {int(tot[f'n_{col}'].iloc[0])} captures {what}")
    d.items(lines)
    d.table("post_capture_limits", e, "Captures over the joint torque limits (ratio > 1) and over 1 % residual rate, per " + ", ".join(by))
